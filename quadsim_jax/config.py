"""Static settings and vmappable physical parameters of the QuadSim environment.

`EnvConfig` holds what fixes shapes and control flow (hashable, static under jit); `EnvParams` holds the
values one may vmap over, with the derived quantities (hover speed, torque, soft and hard limits) as its
properties. What every field accepts is `quadsim_jax.field_ranges` (`FIELD_RANGES`, re-exported here), enforced
by `quadsim_jax.validation` after the conversion to the working dtype; the conditions across fields are here.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from quadsim_jax.field_ranges import (
    FIELD_RANGES,
    INTEGRATORS,
    MAX_EPISODE_STEPS,
    MAX_SUBSTEPS,
    OBSERVATION_SCALES,
    PARAM_DEFAULTS,
    PARAM_SHAPES,
    REFERENCE_MODES,
    RESET_MODES,
    TORQUE_LIMIT_RANGE,
    check_param,
    check_setting,
    ranges_markdown,
)
from quadsim_jax.validation import ANGLE_INDEX, RATE_INDEX, require, working_dtype

__all__ = [
    "ANGLE_INDEX",
    "FIELD_RANGES",
    "INTEGRATORS",
    "MAX_EPISODE_STEPS",
    "MAX_SUBSTEPS",
    "OBSERVATION_SCALES",
    "PARAM_DEFAULTS",
    "PARAM_SHAPES",
    "RATE_INDEX",
    "REFERENCE_MODES",
    "RESET_MODES",
    "TORQUE_LIMIT_RANGE",
    "EnvConfig",
    "EnvParams",
    "check_compatible",
    "check_param_shapes",
    "make_params",
    "ranges_markdown",
]


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static settings: anything that changes shapes or control flow. Hashable."""

    nonlinear: bool = True
    stochastic: bool = False
    sim_freq: float = 250.0  # Hz, integrator steps per second
    control_freq: float = 50.0  # Hz, env steps per second (action held over the substeps)
    t_start: float = 0.0  # s
    t_end: float = 5.0  # s
    integrator: str = "dopri5"
    reset_mode: str = "fresh"
    reference_mode: str = "random"
    random_initial_attitude: bool = False
    terminate_on_soft_limit: bool = True
    observation_scale: str = "none"  # "limits": each error over its limit (angles pi, rates soft_rate_limit)
    motor_saturation: bool = False
    action_delay: int = 0  # control steps between an action and its effect
    inertia_randomization: float = 0.0  # relative half-width: I_i ~ I_i * U[1 - r, 1 + r]
    motor_randomization: float = 0.0  # relative half-width for the rotor constants b and k

    def __post_init__(self):
        dtype = working_dtype()
        for field in dataclasses.fields(self):
            value = check_setting(field.name, getattr(self, field.name), dtype)
            object.__setattr__(self, field.name, value)  # canonical Python bool / int / float / str
        ratio = self.sim_freq / self.control_freq
        require(
            abs(ratio - round(ratio)) < 1e-9 and 1 <= round(ratio) <= MAX_SUBSTEPS,
            "sim_freq",
            f"a whole multiple (1 to {MAX_SUBSTEPS}) of control_freq={self.control_freq}",
            self.sim_freq,
        )
        require(self.t_end > self.t_start, "t_end", f"greater than t_start={self.t_start}", self.t_end)
        steps = (self.t_end - self.t_start) * self.control_freq
        require(
            abs(steps - round(steps)) < 1e-6 and 1 <= round(steps) <= MAX_EPISODE_STEPS,
            "t_end",
            f"an episode of a whole number (1 to {MAX_EPISODE_STEPS}) of control steps at "
            f"control_freq={self.control_freq} from t_start={self.t_start}",
            self.t_end,
        )

    @property
    def substeps(self) -> int:
        """Integrator steps per env step."""
        return int(round(self.sim_freq / self.control_freq))

    @property
    def dt(self) -> float:
        """Control period in seconds."""
        return 1.0 / self.control_freq

    @property
    def episode_steps(self) -> int:
        """Env steps in one episode."""
        return int(round((self.t_end - self.t_start) * self.control_freq))

    @property
    def randomizes_params(self) -> bool:
        """Whether reset draws per-env physical parameters."""
        return self.inertia_randomization > 0 or self.motor_randomization > 0


@struct.dataclass
class EnvParams:
    """Physical, noise and cost parameters (paper Tables 1 and 2). A pytree: vmap over any field."""

    inertia: jax.Array  # (3,) Ixx, Iyy, Izz in kg m^2
    mass: jax.Array  # () kg
    gravity: jax.Array  # () m/s^2
    arm: jax.Array  # () moment arm d in m
    thrust_coeff: jax.Array  # () b in N s^2
    drag_coeff: jax.Array  # () k in N m s^2
    w_max: jax.Array  # () rotor speed limit in rad/s
    soft_rate_limit: jax.Array  # (3,) rad/s, IMU range
    input_cap: jax.Array  # (3,) fraction of U_max the agent may command, in [1e-6, 1]
    actuator_tau: jax.Array  # () first-order actuator time constant in s; 0 is off
    process_noise_mean: jax.Array  # (6,) added to xdot
    process_noise_var: jax.Array  # (6,)
    measurement_noise_mean: jax.Array  # (6,) added to the observed state
    measurement_noise_var: jax.Array  # (6,)
    q_coeffs: jax.Array  # (6,) state cost weights before normalisation
    r_coeffs: jax.Array  # (3,) input cost weights before normalisation
    initial_state: jax.Array  # (6,) [phi, phidot, theta, thetadot, psi, psidot]
    reference: jax.Array  # (6,) constant reference, used when reference_mode == "constant"

    @property
    def w_hover(self) -> jax.Array:
        """Rotor speed at hover, sqrt(m g / 4 b), in rad/s (the paper's w_min)."""
        return jnp.sqrt(self.mass * self.gravity / (4.0 * self.thrust_coeff))

    @property
    def u_max(self) -> jax.Array:
        """(3,) torque each axis reaches alone from hover, in N m."""
        dw2 = self.w_max**2 - self.w_hover**2
        roll_pitch = self.arm * self.thrust_coeff * dw2
        return jnp.stack([roll_pitch, roll_pitch, 2.0 * self.drag_coeff * dw2])

    @property
    def u_limit(self) -> jax.Array:
        """(3,) torque commanded by an action of 1, in N m: input_cap * u_max."""
        return self.input_cap * self.u_max

    @property
    def soft_limits(self) -> jax.Array:
        """(6,) soft state limits (pi on angles, IMU range on rates)."""
        pi = jnp.full_like(self.soft_rate_limit, jnp.pi)
        return jnp.stack([pi, self.soft_rate_limit], axis=-1).reshape(6)

    def hard_limits(self, duration: float) -> jax.Array:
        """(6,) hard state limits over an episode of `duration` seconds: rates u_max / I * duration."""
        rates = self.u_max / self.inertia * duration
        pi = jnp.full_like(rates, jnp.pi)
        return jnp.stack([pi, rates], axis=-1).reshape(6)

    @property
    def q_matrix_diag(self) -> jax.Array:
        """(6,) diagonal of Q = diag(q_c / soft^2)."""
        return self.q_coeffs / self.soft_limits**2

    @property
    def r_matrix_diag(self) -> jax.Array:
        """(3,) diagonal of R = diag(r_c / u_limit^2), in 1/(N m)^2."""
        return self.r_coeffs / self.u_limit**2

    @property
    def cost_normaliser(self) -> jax.Array:
        """Sum of all cost coefficients; the per-step cost is divided by it."""
        return jnp.sum(self.q_coeffs) + jnp.sum(self.r_coeffs)


def make_params(**overrides: Any) -> EnvParams:
    """Builds validated `EnvParams` from the paper's defaults and `overrides` (None keeps a default).

    Raises TypeError for an unknown name or a value of the wrong type, ValueError for a wrong shape or a value
    outside `FIELD_RANGES` (checked in the working dtype) or breaking a condition across fields.
    """
    unknown = set(overrides) - set(PARAM_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown parameter(s) {sorted(unknown)}; allowed: {sorted(PARAM_DEFAULTS)}")
    given = {**PARAM_DEFAULTS, **{k: v for k, v in overrides.items() if v is not None}}
    dtype = working_dtype()
    arrays = {name: check_param(name, value, dtype) for name, value in given.items()}
    with jax.ensure_compile_time_eval():  # concrete values even when built inside a jitted function
        params = EnvParams(**{name: jnp.asarray(value, dtype=dtype) for name, value in arrays.items()})
        _check_relations(params, given)
    return params


def check_param_shapes(params: Any) -> None:
    """Raises ValueError naming the first field of `params` (one env's `EnvParams`, checked at trace time under
    jit and vmap) whose shape is not its own, or TypeError if `params` is not an `EnvParams`."""
    if not isinstance(params, EnvParams):
        raise TypeError(f"params must be an EnvParams (quadsim_jax.make_params); got {type(params).__name__}")
    for name in PARAM_DEFAULTS:
        shape, expected = np.shape(getattr(params, name)), PARAM_SHAPES.get(name, ())
        if shape != expected:
            raise ValueError(f"params.{name} must have shape {expected} for one env; got {shape}")


def check_compatible(config: EnvConfig, params: EnvParams) -> None:
    """Conditions across `EnvConfig` and `EnvParams`: the weakest randomised motors must still hover and act."""
    r = config.motor_randomization
    if r > 0:
        with jax.ensure_compile_time_eval():
            _check_weakest_motors(params, r)


def _check_weakest_motors(params: EnvParams, r: float) -> None:
    weakest = params.replace(thrust_coeff=params.thrust_coeff * (1 - r), drag_coeff=params.drag_coeff * (1 - r))
    subject = f"small enough that w_max={float(params.w_max):g} rad/s stays "
    derived = _derived(weakest)
    _require_above_hover(weakest, derived, "motor_randomization", r, subject, "(1 - r)")
    u_limit = derived["u_limit"]
    require(
        _torque_limits_ok(u_limit),
        "motor_randomization",
        f"small enough that the torque limits input_cap * U_max stay in [{TORQUE_LIMIT_RANGE[0]:g}, "
        f"{TORQUE_LIMIT_RANGE[1]:g}] N m with b, k scaled by (1 - r): {u_limit}",
        r,
    )


def _require_above_hover(
    params: EnvParams,
    derived: dict[str, np.ndarray],
    field: str,
    value: Any,
    subject: str = "",
    scale: str = "",
    note: str = "",
):
    """Raises ValueError naming `field` unless `params.w_max` exceeds the hover speed (`derived`: its `_derived`)."""
    w_hover = float(derived["w_hover"])
    hover = f"the hover speed sqrt(m g / 4 b{' ' + scale if scale else ''}) = {w_hover:.6g} rad/s"
    require(bool(params.w_max > w_hover), field, f"{subject}above {hover}{note}", value)


def _check_relations(params: EnvParams, given: dict[str, Any]) -> None:
    inputs = f" (mass={given['mass']!r}, gravity={given['gravity']!r}, thrust_coeff={given['thrust_coeff']!r})"
    derived = _derived(params)
    _require_above_hover(params, derived, "w_max", given["w_max"], note=inputs)
    low, high = TORQUE_LIMIT_RANGE
    require(
        _torque_limits_ok(derived["u_limit"]),
        "input_cap",
        f"such that the torque limits input_cap * U_max lie in [{low:g}, {high:g}] N m; with U_max = "
        f"{derived['u_max'].tolist()} N m (from arm, thrust_coeff, drag_coeff, w_max, mass, gravity) they are "
        f"{derived['u_limit'].tolist()}",
        given["input_cap"],
    )
    soft = np.asarray(params.soft_rate_limit)
    rates = np.asarray(params.reference)[np.array(RATE_INDEX)]
    require(
        bool(np.all(np.abs(rates) <= soft)),
        "reference",
        f"within +-soft_rate_limit = {soft.tolist()} rad/s on its rates (entries 1, 3, 5)",
        given["reference"],
    )
    require(
        float(jnp.sum(params.q_coeffs) + jnp.sum(params.r_coeffs)) > 0,
        "q_coeffs",
        f"cost coefficients that do not all vanish (with r_coeffs={given['r_coeffs']!r})",
        given["q_coeffs"],
    )


def _derived(params: EnvParams) -> dict[str, np.ndarray]:
    """The derived quantities the relation checks read, from one jitted program (op by op, a process's first check
    would compile each operation)."""
    return {name: np.asarray(value) for name, value in _derived_program(params).items()}


@jax.jit
def _derived_program(params: EnvParams) -> dict[str, jax.Array]:
    return {"w_hover": params.w_hover, "u_max": params.u_max, "u_limit": params.u_limit}


def _torque_limits_ok(u_limit: np.ndarray) -> bool:
    low, high = TORQUE_LIMIT_RANGE
    return bool(np.all(np.isfinite(u_limit) & (u_limit >= low) & (u_limit <= high)))
