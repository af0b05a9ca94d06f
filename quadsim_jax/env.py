"""The QuadSim attitude-tracking environment as pure, jittable `reset` and `step` functions."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from quadsim_jax import dynamics, noise
from quadsim_jax.config import (
    ANGLE_INDEX,
    PARAM_DEFAULTS,
    EnvConfig,
    EnvParams,
    check_compatible,
    check_param_shapes,
    make_params,
)
from quadsim_jax.integrators import TABLEAUX, second_order_rk_step
from quadsim_jax.tracking import (
    check_action,
    exceeds_soft_limits,
    observation,
    reward,
    sanitize_action,
    tracking_error,
    wrap_state_angles,
)

STATE_SIZE = 6  # [phi, phidot, theta, thetadot, psi, psidot]
OBS_SIZE = STATE_SIZE  # the observation: the state's tracking error, scaled as configured
ACTION_SIZE = 3
NONFINITE_REWARD = -1.0  # reported for a non-finite step's reward: the floor of rewards inside the soft limits


@struct.dataclass
class EnvState:
    """One env's state; a batch is the same pytree with a leading axis on every array.

    Nothing is stored twice: a deterministic env keeps no measured state beside `x` (`measured` is None),
    and an env whose parameters are neither randomised nor given to `reset` keeps none (`params` is None: it
    steps with the env's own), so `jax.vmap(env.reset)` makes a batch that holds the parameters once.
    """

    x: jax.Array  # (6,) noise-free dynamics state [phi, phidot, theta, thetadot, psi, psidot]
    obs: jax.Array  # (6,) wrapped tracking error reference - x_measured, scaled by observation_scale
    reference: jax.Array  # (6,) reference state; rate references are 0
    torque: jax.Array  # (3,) torque realised over the last step, N m
    action_queue: jax.Array  # (action_delay, 3) actions waiting to take effect
    step: jax.Array  # () int32 env steps taken in this episode
    time: jax.Array  # () s, t_start + step / control_freq
    reward: jax.Array  # () reward of the last step
    terminated: jax.Array  # () bool: a rate left its soft limit, or the state, observation or reward is non-finite
    truncated: jax.Array  # () bool: the episode reached t_end without terminating
    key: jax.Array  # PRNG key for the next random draw
    measured: jax.Array | None  # (6,) x plus measurement noise; None when the env is deterministic
    params: EnvParams | None  # this episode's parameters; None when they are the env's own

    @property
    def done(self) -> jax.Array:
        """Whether the episode ended at the last step."""
        return self.terminated | self.truncated

    @property
    def x_measured(self) -> jax.Array:
        """(6,) the state as measured: `x` plus measurement noise (`x` itself when deterministic)."""
        return self.x if self.measured is None else self.measured


@struct.dataclass
class QuadSimEnv:
    """Quadcopter attitude tracking with QuadSim's rotational dynamics.

    - observation: float (6,) tracking error `reference - x_measured`, angles wrapped to [-pi, pi); with
      `observation_scale="limits"` each entry over its limit (angles over pi, rates over `soft_rate_limit`).
    - action: float (3,) in [-1, 1], scaled to torques `a * params.u_limit`; values outside are clipped
      and non-finite entries are replaced by 0 (no torque), so no action can poison the state. One env takes
      shape (3,) exactly (checked when traced: anything else is a ValueError); step a batch with `jax.vmap`.
    - torque: within +-`params.u_limit`, except that with `motor_saturation` clipped rotors can cross-couple
      into yaw (|U3| up to the rotor envelope 2 k w_max^2); roll and pitch never exceed their command.
    - reward: float () `-(e'Qe + u'Ru) / (sum q_c + sum r_c)` on the true error after the step.
    - termination: a rate leaves its soft limit (if `terminate_on_soft_limit`), or the state, the
      observation or the reward of the step is non-finite. Such a step still reports finite values: a
      non-finite reward reads `NONFINITE_REWARD` = -1 (the lowest reward of any state inside the soft limits
      at zero rate reference and torques within `u_limit`; the later original QuadSim code also returns -1
      and ends the episode on a NaN action or a failed integration), non-finite observation entries read 0
      (in `obs`); `x` keeps the non-finite state, for diagnosis, until the next reset.
    - truncation: `t_end` reached; never reported as termination.
    - angles: wrapped to [-pi, pi) after every step and at reset (the initial state's and a constant
      reference's angles may be given as any finite value; `make` stores them wrapped).
    """

    config: EnvConfig = struct.field(pytree_node=False)
    params: EnvParams

    @property
    def observation_size(self) -> int:
        """Length of the observation vector."""
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        """Length of the action vector."""
        return ACTION_SIZE

    def reset(self, key: jax.Array, params: EnvParams | None = None) -> EnvState:
        """Starts an episode from the initial state with a reference drawn as configured.

        `params` (default: the env's) are this episode's parameters before randomisation; given ones are
        carried in the state.
        """
        key, k_params, k_x0, k_ref, k_obs = jax.random.split(key, 5)
        params = self._draw_params(k_params, params)
        x = self._initial_state(k_x0, self._or_own(params))
        return self._begin(key, k_ref, k_obs, x, params)

    def params_of(self, state: EnvState) -> EnvParams:
        """The parameters `state` steps with: its own, or the env's where it carries none.

        The env's own pass an optimisation barrier, so XLA computes with them as with any carried values
        (no constant folding, no division turned into a multiplication): the numbers do not depend on
        whether a batch carries its parameters.
        """
        return jax.lax.optimization_barrier(self.params) if state.params is None else state.params

    def _or_own(self, params: EnvParams | None) -> EnvParams:
        """`params`, or the env's own where None (as constants: the reset path; `params_of` is the step's)."""
        return self.params if params is None else params

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advances one control period with `action` held over the integrator substeps."""
        cfg, params = self.config, self.params_of(state)
        action = sanitize_action(check_action(action, ACTION_SIZE))
        if cfg.action_delay:
            queue = jnp.concatenate([state.action_queue[1:], action[None]], axis=0)
            action = state.action_queue[0]
        else:
            queue = state.action_queue
        command = action * params.u_limit
        if cfg.motor_saturation:
            command = dynamics.saturate_at_motors(command, params)

        key = state.key
        if cfg.stochastic:
            key, normals = noise.next_key_and_normals(key, 2 * STATE_SIZE)
            process_noise = _scaled(normals[:STATE_SIZE], params.process_noise_mean, params.process_noise_var)
            measurement_noise = _scaled(
                normals[STATE_SIZE:], params.measurement_noise_mean, params.measurement_noise_var
            )
        else:
            process_noise = None

        (angles, rates), torque = self._integrate(state.x, state.torque, command, process_noise, params)
        x = dynamics.join((dynamics.wrap_angle(angles), rates))
        error = tracking_error(state.reference, x)
        if cfg.stochastic:
            measured = x + measurement_noise
            obs = tracking_error(state.reference, measured)
        else:
            measured, obs = None, error
        step = state.step + 1
        r = reward(error, torque, params)
        terminated = ~(jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(obs)) & jnp.isfinite(r))
        if cfg.terminate_on_soft_limit:
            terminated |= exceeds_soft_limits(x, params)
        obs = observation(jnp.where(jnp.isfinite(obs), obs, 0.0), params, cfg.observation_scale)
        return state.replace(
            x=x,
            measured=measured,
            obs=obs,
            torque=torque,
            action_queue=queue,
            step=step,
            time=self._time(step),
            reward=jnp.where(jnp.isfinite(r), r, NONFINITE_REWARD),
            terminated=terminated,
            truncated=(step >= cfg.episode_steps) & ~terminated,
            key=key,
        )

    def step_autoreset(
        self, state: EnvState, action: jax.Array, params: EnvParams | None = None
    ) -> tuple[EnvState, jax.Array]:
        """`step`, then `autoreset`; also returns the step's own observation (the last one where it ended one).

        Its signature fits `jax.lax.scan`: the final observations come out stacked.
        """
        stepped = self.step(state, action)
        return self.autoreset(stepped, params), stepped.obs

    def autoreset(self, state: EnvState, params: EnvParams | None = None) -> EnvState:
        """Where `state.done`, the next episode's first state (a genuinely new one); `state` elsewhere.

        Reward and flags stay those of the finished step. The new episode draws a new reference and new
        randomised parameters (from `params`, default the env's) from the state's key; in "persistent"
        mode the dynamics state carries over unless it left its soft limits. Parameters given to `reset`
        carry over to the next episode unless `params` or randomisation replace them.
        """
        fresh = self._next_episode(state, params).replace(
            reward=state.reward, terminated=state.terminated, truncated=state.truncated
        )
        if fresh.params is None and state.params is not None:
            fresh = fresh.replace(params=state.params)
        elif state.params is None and fresh.params is not None:
            state = state.replace(params=self.params)
        return select(state.done, fresh, state)

    def next_episode(self, state: EnvState, params: EnvParams | None = None) -> EnvState:
        """The first state of the episode after `state`, honouring `reset_mode`.

        Its parameters are `params` or the env's (randomised as configured), not those `state` carries; the
        result carries parameters wherever `state` does.
        """
        fresh = self._next_episode(state, params)
        return fresh.replace(params=self.params) if fresh.params is None and state.params is not None else fresh

    def _next_episode(self, state: EnvState, params: EnvParams | None) -> EnvState:
        if self.config.reset_mode == "fresh":
            return self.reset(state.key, params)
        key, k_params, k_x0, k_ref, k_obs = jax.random.split(state.key, 5)
        new_params = self._draw_params(k_params, params)
        keep = jnp.all(jnp.isfinite(state.x)) & ~exceeds_soft_limits(state.x, self.params_of(state))
        fallback = self._initial_state(k_x0, self._or_own(new_params))
        return self._begin(key, k_ref, k_obs, jnp.where(keep, state.x, fallback), new_params)

    def _begin(self, key, k_ref, k_obs, x, params) -> EnvState:
        """The first state of an episode from `x`; `params` None for the env's own."""
        own = self._or_own(params)
        reference = self._draw_reference(k_ref, own)
        measured = self._measure(k_obs, x, own) if self.config.stochastic else None
        obs = observation(
            tracking_error(reference, x if measured is None else measured), own, self.config.observation_scale
        )
        dtype = x.dtype
        return EnvState(
            x=x,
            obs=obs,
            reference=reference,
            torque=jnp.zeros(ACTION_SIZE, dtype),
            action_queue=jnp.zeros((self.config.action_delay, ACTION_SIZE), dtype),
            step=jnp.zeros((), jnp.int32),
            time=self._time(jnp.zeros((), jnp.int32)),
            reward=jnp.zeros((), dtype),
            terminated=jnp.zeros((), bool),
            truncated=jnp.zeros((), bool),
            key=key,
            measured=measured,
            params=params,
        )

    def _integrate(self, x, torque, command, process_noise, params):
        """The substeps of one control period, axis by axis, torque lagging toward `command`.

        Angles, rates and torques are carried as one array per axis (`dynamics.Axes`): a vmapped batch then
        steps as independent elementwise arrays, which every XLA:CPU version compiles to tight loops.
        """
        cfg = self.config
        tableau = TABLEAUX[cfg.integrator]
        h = 1.0 / cfg.sim_freq
        lagged = params.actuator_tau > 0
        lag = jnp.where(lagged, -jnp.expm1(-h / params.actuator_tau), 1.0)
        inertia, command = dynamics.axes(params.inertia), dynamics.axes(command)
        angle_noise, rate_noise = (
            (None, None) if process_noise is None else map(dynamics.axes, dynamics.split(process_noise))
        )

        def substep(_, carry):
            z, u = carry
            u = tuple(jnp.where(lagged, ui + lag * (ci - ui), ci) for ui, ci in zip(u, command))

            def g(_, rates):
                accel = dynamics.euler_rate_derivatives(rates, u, inertia, cfg.nonlinear)
                return accel if rate_noise is None else jax.tree.map(jnp.add, accel, rate_noise)

            return second_order_rk_step(tableau, g, z, h, drift=angle_noise), u

        angles, rates = dynamics.split(x)
        # A rolled loop: its carry is where XLA materialises the state, so no substep is fused (and
        # recomputed) into the consumers of the next one.
        start = ((dynamics.axes(angles), dynamics.axes(rates)), dynamics.axes(torque))
        (angles, rates), u = jax.lax.fori_loop(0, cfg.substeps, substep, start)
        return (jnp.stack(angles), jnp.stack(rates)), jnp.stack(u)

    def _measure(self, key, x, params):
        return x + _gaussian(key, params.measurement_noise_mean, params.measurement_noise_var)

    def _time(self, step):
        return self.config.t_start + step.astype(self.params.mass.dtype) * self.config.dt

    def _initial_state(self, key, params):
        x = params.initial_state
        if self.config.random_initial_attitude:
            angles = jax.random.uniform(key, (3,), x.dtype, -jnp.pi, jnp.pi)
            x = x.at[np.array(ANGLE_INDEX)].set(angles)
        return wrap_state_angles(x)

    def _draw_reference(self, key, params):
        mode = self.config.reference_mode
        given = wrap_state_angles(params.reference)
        if mode == "constant":
            return given
        dtype = params.reference.dtype
        k_angles, k_axis = jax.random.split(key)
        angles = jax.random.uniform(k_angles, (3,), dtype, -jnp.pi, jnp.pi)
        if mode == "random_axis":
            axis = jax.random.randint(k_axis, (), 0, 3)
            angles = jnp.where(jnp.arange(3) == axis, angles, given[np.array(ANGLE_INDEX)])
        return wrap_state_angles(jnp.zeros(STATE_SIZE, dtype).at[np.array(ANGLE_INDEX)].set(angles))

    def _draw_params(self, key, params):
        """`params` randomised as configured (the env's where None); None if neither given nor randomised."""
        cfg = self.config
        if params is not None:
            check_param_shapes(params)
        if not cfg.randomizes_params:
            return params
        params = self._or_own(params)
        k_inertia, k_motor = jax.random.split(key)
        dtype = params.inertia.dtype
        r_i, r_m = cfg.inertia_randomization, cfg.motor_randomization
        inertia_scale = jax.random.uniform(k_inertia, (3,), dtype, 1.0 - r_i, 1.0 + r_i)
        motor_scale = jax.random.uniform(k_motor, (2,), dtype, 1.0 - r_m, 1.0 + r_m)
        return params.replace(
            inertia=params.inertia * inertia_scale,
            thrust_coeff=params.thrust_coeff * motor_scale[0],
            drag_coeff=params.drag_coeff * motor_scale[1],
        )


def select(mask: jax.Array, new: Any, old: Any) -> Any:
    """The pytree of `new`'s leaves where `mask` holds and `old`'s elsewhere; `mask`'s shape leads every leaf's."""

    def pick(a, b):
        return jnp.where(jnp.reshape(mask, mask.shape + (1,) * (jnp.ndim(a) - mask.ndim)), a, b)

    return jax.tree.map(pick, new, old)


def _wrapped_given(x: jax.Array) -> jax.Array:
    """`wrap_state_angles` of a given (concrete) state, skipped when its angles are inside already: the same
    bits, without compiling each of its operations on a process's first `make`."""
    angles = np.asarray(x)[np.array(ANGLE_INDEX)]
    return x if np.all((angles >= -np.pi) & (angles < np.pi)) else wrap_state_angles(x)


def _gaussian(key, mean, var):
    return _scaled(jax.random.normal(key, mean.shape, mean.dtype), mean, var)


def _scaled(normals, mean, var):
    return mean + jnp.sqrt(var) * normals.astype(mean.dtype)


_CONFIG_FIELDS = {f for f in EnvConfig.__dataclass_fields__}


def make(**kwargs: Any) -> QuadSimEnv:
    """Builds an environment; each keyword is an `EnvConfig` field or an `EnvParams` field.

    Giving `reference` without `reference_mode` selects the constant reference. Every value is validated
    (`quadsim_jax.config.FIELD_RANGES`: TypeError for a wrong type, ValueError otherwise, naming the field);
    the angles of `initial_state` and `reference` are stored wrapped to [-pi, pi).
    """
    unknown = set(kwargs) - _CONFIG_FIELDS - set(PARAM_DEFAULTS)
    if unknown:
        raise TypeError(
            f"unknown parameter(s) {sorted(unknown)}; allowed: {sorted(PARAM_DEFAULTS)}; "
            f"or a setting: {sorted(_CONFIG_FIELDS)}"
        )
    config_kwargs = {k: v for k, v in kwargs.items() if k in _CONFIG_FIELDS}
    param_kwargs = {k: v for k, v in kwargs.items() if k not in _CONFIG_FIELDS}
    if kwargs.get("reference") is not None and "reference_mode" not in kwargs:
        config_kwargs["reference_mode"] = "constant"
    config = EnvConfig(**config_kwargs)
    params = make_params(**param_kwargs)
    check_compatible(config, params)
    params = params.replace(
        initial_state=_wrapped_given(params.initial_state), reference=_wrapped_given(params.reference)
    )
    return QuadSimEnv(config=config, params=params)
