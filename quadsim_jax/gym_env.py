"""Gymnasium adapters over the jitted core: a `gymnasium.Env` and a batched `gymnasium.vector.VectorEnv`.

Both keep the environment state on the device as one packed `uint32` buffer and bring back, per call, a
single small float array holding the observation, reward, flags and the info quantities: one jit dispatch
and one device-to-host transfer per step. Everything returned is NumPy.

Seeding: `reset(seed=s)` starts from the core's `env.reset(jax.random.PRNGKey(s mod 2**32))`, so the
adapter's trajectory is the core's for the same seed and actions. A later `reset()` without a seed starts
the core's next episode from the state's own key (`QuadSimEnv.next_episode`, honouring `reset_mode`).
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadsim_jax import dynamics
from quadsim_jax.config import RATE_INDEX
from quadsim_jax.env import ACTION_SIZE, OBS_SIZE, EnvState, QuadSimEnv, make

NOISE_SIGMAS = 10.0  # Gaussian noise is bounded at this many standard deviations in the observation bounds
SEED_MODULUS = 2**32  # a seed selects the key jax.random.PRNGKey(seed mod SEED_MODULUS)

# Layout of the per-env float array returned to the host: (name, length).
OUTPUT_FIELDS = (
    ("obs", OBS_SIZE),
    ("reward", 1),
    ("terminated", 1),
    ("truncated", 1),
    ("final_obs", OBS_SIZE),
    ("x", 6),
    ("reference", OBS_SIZE),
    ("torque", ACTION_SIZE),
    ("rotor_speeds", 4),
    ("time", 1),
)
STEP_FIELDS = ("obs", "reward", "terminated", "truncated", "final_obs")  # what a same-step VecEnv needs
INFO_FIELDS = ("x", "reference", "torque", "rotor_speeds", "time")  # what the info dicts carry
_SIZES = dict(OUTPUT_FIELDS)


def output_slices(fields: tuple[str, ...]) -> dict[str, slice]:
    """Column slices of each field in an output array made of `fields`, in that order."""
    offsets = np.cumsum([0] + [_SIZES[name] for name in fields])
    return {name: slice(int(a), int(b)) for name, a, b in zip(fields, offsets[:-1], offsets[1:])}


def env_outputs(state: EnvState, fields: tuple[str, ...]) -> jax.Array:
    """(..., sum of sizes) float array of the named quantities of a (batched) state, in `fields` order."""
    dtype = state.obs.dtype
    rotor_speeds = jnp.sqrt(jnp.maximum(_rotor_speeds_squared(state.torque, state.params), 0.0))
    values = {
        "obs": state.obs,
        "reward": state.reward[..., None],
        "terminated": state.terminated[..., None].astype(dtype),
        "truncated": state.truncated[..., None].astype(dtype),
        "final_obs": state.final_obs,
        "x": state.x,
        "reference": state.reference,
        "torque": state.torque,
        "rotor_speeds": rotor_speeds,
        "time": state.time[..., None],
    }
    return jnp.concatenate([values[name].astype(dtype) for name in fields], axis=-1)


def _rotor_speeds_squared(torque: jax.Array, params) -> jax.Array:
    batch = torque.ndim - 1
    fn = dynamics.rotor_speeds_squared
    for _ in range(batch):
        fn = jax.vmap(fn)
    return fn(torque, params)


class StateCodec:
    """Packs an `EnvState` (optionally batched) into one `uint32` array and back, bit for bit."""

    def __init__(self, example: EnvState):
        leaves, self.treedef = jax.tree.flatten(example)
        self.shapes = tuple(tuple(leaf.shape) for leaf in leaves)
        self.dtypes = tuple(jnp.dtype(leaf.dtype) for leaf in leaves)
        words = [int(np.prod(s, dtype=int)) * max(1, d.itemsize // 4)
                 for s, d in zip(self.shapes, self.dtypes)]
        self.offsets = tuple(int(o) for o in np.cumsum([0] + words))

    @property
    def size(self) -> int:
        """Words per env."""
        return self.offsets[-1]

    def pack(self, state: EnvState) -> jax.Array:
        """(..., size) uint32 words of `state`; leading axes are batch axes."""
        leaves = jax.tree.leaves(state)
        lead = leaves[0].shape[: leaves[0].ndim - len(self.shapes[0])]
        return jnp.concatenate([_to_words(leaf).reshape(lead + (-1,)) for leaf in leaves], axis=-1)

    def unpack(self, words: jax.Array) -> EnvState:
        """The `EnvState` packed in `words`."""
        lead = words.shape[:-1]
        leaves = [
            _from_words(words[..., a:b], lead + shape, dtype)
            for shape, dtype, a, b in zip(self.shapes, self.dtypes, self.offsets[:-1], self.offsets[1:])
        ]
        return jax.tree.unflatten(self.treedef, leaves)


def _to_words(leaf: jax.Array) -> jax.Array:
    if leaf.dtype == jnp.bool_:
        return leaf.astype(jnp.uint32)
    if leaf.dtype.itemsize < 4:
        narrow = jnp.dtype(f"uint{8 * leaf.dtype.itemsize}")
        return jax.lax.bitcast_convert_type(leaf, narrow).astype(jnp.uint32)
    return jax.lax.bitcast_convert_type(leaf, jnp.uint32)


def _from_words(words: jax.Array, shape: tuple[int, ...], dtype: jnp.dtype) -> jax.Array:
    if dtype == jnp.bool_:
        return words.reshape(shape) != 0
    if dtype.itemsize < 4:
        narrow = words.reshape(shape).astype(jnp.dtype(f"uint{8 * dtype.itemsize}"))
        return jax.lax.bitcast_convert_type(narrow, dtype)
    per_item = dtype.itemsize // 4
    return jax.lax.bitcast_convert_type(words.reshape(shape + ((per_item,) if per_item > 1 else ())), dtype)


def observation_bound(env: QuadSimEnv) -> np.ndarray:
    """(6,) finite bound on |observation|: pi on angle errors, a momentum bound on rate errors.

    Rates: |I w| grows at most by the torque norm (Euler's equations keep |L| under zero torque), from at
    most the soft limit (or the initial rates) under the heaviest randomised inertia; Gaussian noise is
    bounded at `NOISE_SIGMAS` standard deviations.
    """
    cfg, params = env.config, env.params
    r_i, r_m = cfg.inertia_randomization, cfg.motor_randomization
    strongest = params.replace(
        thrust_coeff=params.thrust_coeff * (1 + r_m), drag_coeff=params.drag_coeff * (1 + r_m)
    )
    inertia = np.asarray(params.inertia, np.float64)
    i_low, i_high = inertia * (1 - r_i), inertia * (1 + r_i)
    rates = np.array(RATE_INDEX)
    start = np.maximum(np.asarray(params.soft_rate_limit), np.abs(np.asarray(params.initial_state)[rates]))
    growth = np.linalg.norm(np.asarray(strongest.u_limit, np.float64))
    measure = np.zeros(3)
    if cfg.stochastic:
        process = np.abs(np.asarray(params.process_noise_mean))
        process = process + NOISE_SIGMAS * np.sqrt(params.process_noise_var)
        growth += np.linalg.norm(i_high * process[rates])
        measure = np.abs(np.asarray(params.measurement_noise_mean)) + NOISE_SIGMAS * np.sqrt(
            params.measurement_noise_var
        )
        measure = measure[rates]
    momentum = np.linalg.norm(i_high * start) + growth * (cfg.t_end - cfg.t_start)
    bound = np.full(OBS_SIZE, np.pi)
    bound[rates] = momentum / i_low.min() + measure
    return bound


def make_spaces(env: QuadSimEnv) -> tuple[spaces.Box, spaces.Box]:
    """float32 observation and action `Box` spaces of one env; actions in [-1, 1]^3."""
    bound = observation_bound(env).astype(np.float32)
    observation_space = spaces.Box(-bound, bound, (OBS_SIZE,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
    return observation_space, action_space


class BatchedCore:
    """Jitted batched reset and step functions of a core env over a packed device state.

    `BatchedCore.of(env, fields)` shares one instance, hence one set of compiled functions, between
    adapters built from equal envs.
    """

    _shared: dict[Any, BatchedCore] = {}

    @classmethod
    def of(cls, env: QuadSimEnv, fields: tuple[str, ...]) -> BatchedCore:
        """The shared instance for `env` (compared by settings and parameter values) and `fields`."""
        values = tuple((str(leaf.dtype), np.asarray(leaf).tobytes()) for leaf in jax.tree.leaves(env.params))
        key = (env.config, fields, values)
        if key not in cls._shared:
            cls._shared[key] = cls(env, fields)
        return cls._shared[key]

    def __init__(self, env: QuadSimEnv, fields: tuple[str, ...]):
        self.env = env
        self.fields = fields
        self.slices = output_slices(fields)
        self.codec = StateCodec(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))
        self.dtype = np.dtype(jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs.dtype)

    def empty(self, num_envs: int) -> jax.Array:
        """A packed buffer of `num_envs` envs to be overwritten by a full reset."""
        return jnp.zeros((num_envs, self.codec.size), jnp.uint32)

    @functools.partial(jax.jit, static_argnums=0)
    def reset(self, words: jax.Array, seeds: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Fresh episodes keyed by `PRNGKey(seed)` where `mask`; the others keep their state."""
        fresh = jax.vmap(self.env.reset)(jax.vmap(jax.random.PRNGKey)(seeds))
        state = _select(mask, fresh, self.codec.unpack(words))
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def next_episode(self, words: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The core's next episode from each state's own key where `mask`."""
        state = self.codec.unpack(words)
        state = _select(mask, jax.vmap(self.env.next_episode)(state), state)
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def step(self, words: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        """One step of every env; no reset."""
        state = jax.vmap(self.env.step)(self.codec.unpack(words), actions)
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def step_next_reset(self, words: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Next-step autoreset: envs whose last step ended start their next episode and ignore the action.

        Callers use `step` instead on the calls where no env's last step ended (known from its outputs).
        """
        state = self.codec.unpack(words)
        stepped = jax.vmap(self.env.step)(state, actions)
        state = _select(state.done, jax.vmap(self.env.next_episode)(state), stepped)
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def step_autoreset(self, words: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Same-step autoreset (the core's `step_autoreset`): `final_obs` keeps the last observation."""
        state = jax.vmap(self.env.step_autoreset)(self.codec.unpack(words), actions)
        return self._result(state)

    def _result(self, state: EnvState) -> tuple[jax.Array, jax.Array]:
        return self.codec.pack(state), env_outputs(state, self.fields)

    @functools.partial(jax.jit, static_argnums=0)
    def state(self, words: jax.Array) -> EnvState:
        """The unpacked (batched) `EnvState`."""
        return self.codec.unpack(words)

    def host(self, outputs: jax.Array) -> dict[str, np.ndarray]:
        """One transfer of `outputs`, split into NumPy views per field."""
        array = np.array(outputs)
        return {name: array[..., s] for name, s in self.slices.items()}


def _ended(out: dict[str, np.ndarray]) -> np.ndarray:
    """(num_envs,) bool: whose step just ended an episode, from host outputs."""
    return (out["terminated"][:, 0] > 0) | (out["truncated"][:, 0] > 0)


def _select(mask: jax.Array, new: EnvState, old: EnvState) -> EnvState:
    def pick(a, b):
        return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b)

    return jax.tree.map(pick, new, old)


def make_core(env: QuadSimEnv | None, kwargs: dict[str, Any]) -> QuadSimEnv:
    """The given core env, or one built from settings (never both)."""
    if env is None:
        return make(**kwargs)
    if kwargs:
        raise ValueError(f"pass either env or settings, not both; got env and {sorted(kwargs)}")
    if not isinstance(env, QuadSimEnv):
        raise ValueError(f"env must be a QuadSimEnv; got {type(env).__name__}")
    return env


def check_num_envs(num_envs: Any) -> None:
    """Raises ValueError unless `num_envs` is a positive whole number."""
    if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive whole number; got {num_envs!r}")


def check_render_mode(render_mode: str | None) -> None:
    """Raises ValueError unless `render_mode` is None."""
    if render_mode is not None:
        raise ValueError(f"render_mode must be None (QuadSim does not render); got {render_mode!r}")


def check_options(options: dict[str, Any] | None, allowed: tuple[str, ...]) -> dict[str, Any]:
    """A copy of the reset `options`; raises ValueError on keys outside `allowed`."""
    options = {} if options is None else dict(options)
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"options must only hold {list(allowed) or 'nothing'}; got {sorted(unknown)}")
    return options


def seed_words(seeds: list[int]) -> np.ndarray:
    """uint32 seeds, `seed mod 2**32`, for `jax.random.PRNGKey`."""
    return np.asarray([int(s) % SEED_MODULUS for s in seeds], dtype=np.uint32)


def draw_seeds(rng: np.random.Generator, count: int) -> list[int]:
    """`count` seeds drawn from `rng`."""
    return [int(s) for s in rng.integers(0, SEED_MODULUS, size=count, dtype=np.uint64)]


class QuadSimGymEnv(gymnasium.Env):
    """QuadSim as a `gymnasium.Env`: float32 NumPy observations (6,), actions in [-1, 1]^3.

    `info` holds the true state `x`, the `reference`, the realised `torque` (N m), the `rotor_speeds`
    (rad/s) realising it at hover thrust (negative squares clipped to 0) and the `time` (s).
    Build it from settings (any `EnvConfig` or `EnvParams` field) or from a core `env`.
    """

    metadata = {"render_modes": []}

    def __init__(self, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any):
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        self.render_mode = render_mode
        self.observation_space, self.action_space = make_spaces(self.env)
        self._core = BatchedCore.of(self.env, STEP_FIELDS + INFO_FIELDS)
        self._words: jax.Array | None = None
        self._true = np.ones(1, bool)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode: fresh from `PRNGKey(seed)` if seeded or first, else the core's next episode."""
        super().reset(seed=seed)
        check_options(options, ())
        if seed is None and self._words is not None:
            self._words, outputs = self._core.next_episode(self._words, self._true)
        else:
            seed = draw_seeds(self.np_random, 1)[0] if seed is None else seed
            words = self._core.empty(1) if self._words is None else self._words
            self._words, outputs = self._core.reset(words, seed_words([seed]), self._true)
        out = self._core.host(outputs)
        return out["obs"][0].astype(np.float32), self._info(out)

    def step(self, action):
        """Advances one control period; `terminated` and `truncated` are the core's flags."""
        if self._words is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=self._core.dtype)
        if action.shape != (ACTION_SIZE,):
            raise ValueError(f"action must have shape ({ACTION_SIZE},); got {action.shape}")
        self._words, outputs = self._core.step(self._words, action[None])
        out = self._core.host(outputs)
        return (
            out["obs"][0].astype(np.float32),
            float(out["reward"][0, 0]),
            bool(out["terminated"][0, 0]),
            bool(out["truncated"][0, 0]),
            self._info(out),
        )

    @property
    def state(self) -> EnvState:
        """The core `EnvState` of the current episode (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return jax.tree.map(lambda leaf: leaf[0], self._core.state(self._words))

    @staticmethod
    def _info(out: dict[str, np.ndarray]) -> dict[str, Any]:
        info = {name: out[name][0] for name in INFO_FIELDS}
        info["time"] = float(info["time"][0])
        return info


class QuadSimVectorEnv(VectorEnv):
    """`num_envs` QuadSim envs stepped in one vmapped jitted call, with next-step autoreset.

    After a step that ends an env's episode, that env's next `step` ignores its action and returns the
    first observation of its next episode with reward 0 and both flags false (gymnasium's NEXT_STEP mode).
    `infos` carries the `QuadSimGymEnv` info quantities as (num_envs, ...) arrays with all-true `_name` masks.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, num_envs: int, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any
    ):
        check_num_envs(num_envs)
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.single_observation_space, self.single_action_space = make_spaces(self.env)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._core = BatchedCore.of(self.env, STEP_FIELDS + INFO_FIELDS)
        self._words: jax.Array | None = None
        self._ended = np.zeros(self.num_envs, bool)  # which envs' last step ended an episode

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Fresh episodes; `seed` an int (env i gets seed + i) or a seed per env; `reset_mask` in options."""
        options = check_options(options, ("reset_mask",))
        seeds = self._seeds(seed)
        mask = options.get("reset_mask")
        if mask is None:
            mask = np.ones(self.num_envs, bool)
        elif not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool NumPy array of shape ({self.num_envs},)")
        elif self._words is None and not mask.all():
            raise ValueError("options['reset_mask'] must be all true at the first reset")
        words = self._core.empty(self.num_envs) if self._words is None else self._words
        self._words, outputs = self._core.reset(words, seed_words(seeds), mask)
        out = self._core.host(outputs)
        self._ended = _ended(out)
        return out["obs"].astype(np.float32), self._infos(out)

    def step(self, actions):
        """Steps every env (next-step autoreset); returns batched NumPy results."""
        if self._words is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=self._core.dtype)
        if actions.shape != (self.num_envs, ACTION_SIZE):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_SIZE}); got {actions.shape}")
        restart = self._core.step_next_reset if self._ended.any() else self._core.step
        self._words, outputs = restart(self._words, actions)
        out = self._core.host(outputs)
        self._ended = _ended(out)
        return (
            out["obs"].astype(np.float32),
            out["reward"][:, 0].astype(np.float64),
            out["terminated"][:, 0] > 0,
            out["truncated"][:, 0] > 0,
            self._infos(out),
        )

    @property
    def state(self) -> EnvState:
        """The batched core `EnvState` (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return self._core.state(self._words)

    def _seeds(self, seed) -> list[int]:
        if seed is None:
            return draw_seeds(self.np_random, self.num_envs)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds (one per env); got {len(seeds)}")
        drawn = iter(draw_seeds(self.np_random, self.num_envs))
        return [next(drawn) if s is None else int(s) for s in seeds]

    def _infos(self, out: dict[str, np.ndarray]) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for name in INFO_FIELDS:
            value = out[name]
            infos[name] = value[:, 0] if value.shape[-1] == 1 else value
            infos[f"_{name}"] = np.ones(self.num_envs, bool)
        return infos


VARIANTS = {
    "quadsim_jax/LinearDeterministic-v0": {"nonlinear": False, "stochastic": False},
    "quadsim_jax/LinearStochastic-v0": {"nonlinear": False, "stochastic": True},
    "quadsim_jax/NonlinearDeterministic-v0": {"nonlinear": True, "stochastic": False},
    "quadsim_jax/NonlinearStochastic-v0": {"nonlinear": True, "stochastic": True},
}


def register_envs() -> None:
    """Registers the four variants with gymnasium (`gymnasium.make` and `gymnasium.make_vec`); idempotent."""
    for env_id, settings in VARIANTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="quadsim_jax.gym_env:QuadSimGymEnv",
                vector_entry_point="quadsim_jax.gym_env:QuadSimVectorEnv",
                kwargs=dict(settings),
            )
