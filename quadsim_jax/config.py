"""Static settings and vmappable physical parameters of the QuadSim environment.

`EnvConfig` holds what fixes shapes and control flow (hashable, static under jit); `EnvParams` holds the
values one may vmap over. Derived quantities (hover speed, torque limits, soft and hard limits) are
properties of `EnvParams`, computed here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

RESET_MODES = ("fresh", "persistent")
REFERENCE_MODES = ("random", "random_axis", "constant")
INTEGRATORS = ("dopri5", "rk4", "euler")

ANGLE_INDEX = (0, 2, 4)
RATE_INDEX = (1, 3, 5)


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
    motor_saturation: bool = False
    action_delay: int = 0  # control steps between an action and its effect
    inertia_randomization: float = 0.0  # relative half-width: I_i ~ I_i * U[1 - r, 1 + r]
    motor_randomization: float = 0.0  # relative half-width for the rotor constants b and k

    def __post_init__(self):
        _require(self.sim_freq > 0, "sim_freq", "a positive frequency in Hz", self.sim_freq)
        _require(self.control_freq > 0, "control_freq", "a positive frequency in Hz", self.control_freq)
        ratio = self.sim_freq / self.control_freq
        _require(
            abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
            "sim_freq",
            f"a whole multiple of control_freq={self.control_freq}",
            self.sim_freq,
        )
        _require(self.t_end > self.t_start, "t_end", f"greater than t_start={self.t_start}", self.t_end)
        steps = (self.t_end - self.t_start) * self.control_freq
        _require(
            abs(steps - round(steps)) < 1e-6 and round(steps) >= 1,
            "t_end",
            "an episode of a whole number of control steps",
            self.t_end,
        )
        _require(self.integrator in INTEGRATORS, "integrator", f"one of {INTEGRATORS}", self.integrator)
        _require(self.reset_mode in RESET_MODES, "reset_mode", f"one of {RESET_MODES}", self.reset_mode)
        _require(
            self.reference_mode in REFERENCE_MODES,
            "reference_mode",
            f"one of {REFERENCE_MODES}",
            self.reference_mode,
        )
        _require(
            isinstance(self.action_delay, int) and self.action_delay >= 0,
            "action_delay",
            "a non-negative whole number of control steps",
            self.action_delay,
        )
        for name in ("inertia_randomization", "motor_randomization"):
            value = getattr(self, name)
            _require(0.0 <= value < 1.0, name, "a relative half-width in [0, 1)", value)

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
    input_cap: jax.Array  # (3,) fraction of U_max the agent may command, in (0, 1]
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


PARAM_DEFAULTS: dict[str, Any] = {
    "inertia": (0.0213, 0.02217, 0.0282),
    "mass": 1.587,
    "gravity": 9.81,
    "arm": 0.243,
    "thrust_coeff": 3.7102e-5,
    "drag_coeff": 7.6933e-7,
    "w_max": 494.27,
    "soft_rate_limit": (35.0, 35.0, 35.0),
    "input_cap": (1.0, 1.0, 1.0),
    "actuator_tau": 0.0,
    "process_noise_mean": 0.0,
    "process_noise_var": 0.01,
    "measurement_noise_mean": 0.0,
    "measurement_noise_var": 0.01,
    "q_coeffs": (200.0, 1.0, 200.0, 1.0, 200.0, 1.0),
    "r_coeffs": (10.0, 10.0, 10.0),
    "initial_state": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "reference": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
}

_PARAM_SHAPES = {
    "inertia": (3,),
    "soft_rate_limit": (3,),
    "input_cap": (3,),
    "process_noise_mean": (6,),
    "process_noise_var": (6,),
    "measurement_noise_mean": (6,),
    "measurement_noise_var": (6,),
    "q_coeffs": (6,),
    "r_coeffs": (3,),
    "initial_state": (6,),
    "reference": (6,),
}

_POSITIVE = ("inertia", "mass", "gravity", "arm", "thrust_coeff", "drag_coeff", "w_max", "soft_rate_limit")
_NON_NEGATIVE = ("actuator_tau", "process_noise_var", "measurement_noise_var", "q_coeffs", "r_coeffs")


def make_params(**overrides: Any) -> EnvParams:
    """Builds validated `EnvParams` from the paper's defaults and `overrides`; raises ValueError on bad values."""
    unknown = set(overrides) - set(PARAM_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown parameter(s) {sorted(unknown)}; allowed: {sorted(PARAM_DEFAULTS)}")
    values = {**PARAM_DEFAULTS, **{k: v for k, v in overrides.items() if v is not None}}
    arrays = {name: _as_field(name, value) for name, value in values.items()}
    _validate_values(arrays)
    dtype = jnp.result_type(float)
    return EnvParams(**{name: jnp.asarray(value, dtype=dtype) for name, value in arrays.items()})


def _as_field(name: str, value: Any) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    shape = _PARAM_SHAPES.get(name, ())
    if array.shape != shape:
        if array.ndim == 0 and shape:
            array = np.full(shape, float(array))
        else:
            raise ValueError(f"{name} must have shape {shape} (or be a scalar to broadcast), got {array.shape}")
    return array


def _validate_values(arrays: dict[str, np.ndarray]) -> None:
    for name, array in arrays.items():
        _require(bool(np.all(np.isfinite(array))), name, "finite values", array)
    for name in _POSITIVE:
        _require(bool(np.all(arrays[name] > 0)), name, "values > 0", arrays[name])
    for name in _NON_NEGATIVE:
        _require(bool(np.all(arrays[name] >= 0)), name, "values >= 0", arrays[name])
    cap = arrays["input_cap"]
    _require(bool(np.all((cap > 0) & (cap <= 1))), "input_cap", "fractions of U_max in (0, 1]", cap)
    w_hover = math.sqrt(arrays["mass"] * arrays["gravity"] / (4 * arrays["thrust_coeff"]))
    _require(
        float(arrays["w_max"]) > w_hover,
        "w_max",
        f"above the hover speed sqrt(m g / 4 b) = {w_hover:.2f} rad/s",
        arrays["w_max"],
    )
    _require(
        float(np.sum(arrays["q_coeffs"]) + np.sum(arrays["r_coeffs"])) > 0,
        "q_coeffs",
        "cost coefficients that do not all vanish (with r_coeffs)",
        arrays["q_coeffs"],
    )


def _require(condition: bool, field: str, allowed: str, value: Any) -> None:
    if not condition:
        raise ValueError(f"{field} must be {allowed}; got {value!r}")
