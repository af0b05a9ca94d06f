"""The engine shared by the Gymnasium and Stable-Baselines3 adapters.

The environment state stays on the device as one packed `uint32` buffer per env (`StateCodec`); each call
brings back one small float array holding the observation, reward, flags and info quantities
(`OUTPUT_FIELDS`): one jit dispatch and one device-to-host transfer per step. `BatchedCore` holds the
jitted batched reset and step functions; the validators and seed helpers are the adapters' common
argument handling.

Seeding: a seed `s` starts the core's `env.reset(jax.random.PRNGKey(s mod 2**32))`, so an adapter's
trajectory is the core's for the same seed and actions.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from quadsim_jax import dynamics, tracking
from quadsim_jax.config import PARAM_DEFAULTS, RATE_INDEX, EnvParams, make_params
from quadsim_jax.env import ACTION_SIZE, OBS_SIZE, EnvState, QuadSimEnv, make, select

NOISE_SIGMAS = 10.0  # Gaussian noise is bounded at this many standard deviations in the observation bounds
SEED_MODULUS = 2**32  # a seed in [0, SEED_MODULUS) selects the key jax.random.PRNGKey(seed)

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


def env_outputs(state: EnvState, fields: tuple[str, ...], final_obs: jax.Array | None = None) -> jax.Array:
    """(..., sum of sizes) float array of the named quantities of a (batched) state carrying its params, in
    `fields` order; `final_obs` (default: the state's own observation) is the step's last observation."""
    dtype = state.obs.dtype
    rotor_speeds = jnp.sqrt(jnp.maximum(_rotor_speeds_squared(state.torque, state.params), 0.0))
    values = {
        "obs": state.obs,
        "reward": state.reward[..., None],
        "terminated": state.terminated[..., None].astype(dtype),
        "truncated": state.truncated[..., None].astype(dtype),
        "final_obs": state.obs if final_obs is None else final_obs,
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
        words = [int(np.prod(s, dtype=int)) * max(1, d.itemsize // 4) for s, d in zip(self.shapes, self.dtypes)]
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
    """(6,) bound on |observation|: pi on angle errors, a momentum bound on rate errors (plus the reference's),
    scaled as the observation is (`observation_scale`).

    Rates: |I w| grows at most by the torque norm (Euler's equations keep |L| under zero torque), from at
    most the soft limit (or the initial rates) under the heaviest randomised inertia; Gaussian noise is
    bounded at `NOISE_SIGMAS` standard deviations. The premise is soft-limit termination: without it the
    discrete integrators need not keep |I w| (explicit Euler grows it every substep), so the rate bounds are
    infinite.
    """
    cfg, params = env.config, env.params
    r_i, r_m = cfg.inertia_randomization, cfg.motor_randomization
    strongest = params.replace(thrust_coeff=params.thrust_coeff * (1 + r_m), drag_coeff=params.drag_coeff * (1 + r_m))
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
    bound = np.full(env.observation_size, np.pi)
    bound[rates] = momentum / i_low.min() + measure + np.abs(np.asarray(params.reference)[rates])
    if not cfg.terminate_on_soft_limit:
        bound[rates] = np.inf
    return np.asarray(tracking.observation(bound, params, cfg.observation_scale), np.float64)


def make_spaces(env: QuadSimEnv) -> tuple[spaces.Box, spaces.Box]:
    """float32 observation and action `Box` spaces of one env; actions in [-1, 1]^3."""
    bound = observation_bound(env).astype(np.float32)
    observation_space = spaces.Box(-bound, bound, bound.shape, np.float32)
    action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
    return observation_space, action_space


class BatchedCore:
    """Jitted batched reset and step functions of a core env over a packed device state.

    `BatchedCore.of(env, fields)` shares one instance, hence one set of compiled functions, between
    adapters built from equal envs; the `CACHE_SIZE` most recently used instances are kept.
    """

    CACHE_SIZE = 8
    _shared: collections.OrderedDict[Any, BatchedCore] = collections.OrderedDict()

    @classmethod
    def of(cls, env: QuadSimEnv, fields: tuple[str, ...]) -> BatchedCore:
        """The shared instance for `env` (compared by settings and parameter values) and `fields`."""
        values = tuple((str(leaf.dtype), np.asarray(leaf).tobytes()) for leaf in jax.tree.leaves(env.params))
        key = (env.config, fields, values)
        if key in cls._shared:
            cls._shared.move_to_end(key)
        else:
            cls._shared[key] = cls(env, fields)
            while len(cls._shared) > cls.CACHE_SIZE:
                cls._shared.popitem(last=False)
        return cls._shared[key]

    def __init__(self, env: QuadSimEnv, fields: tuple[str, ...]):
        self.env = env
        self.fields = fields
        self.slices = output_slices(fields)
        example = jax.eval_shape(env.reset, jax.random.PRNGKey(0), env.params)
        self.codec = StateCodec(example)  # params per env: reset options may change them for an episode
        self.dtype = np.dtype(example.obs.dtype)

    def empty(self, num_envs: int) -> jax.Array:
        """A packed buffer of `num_envs` envs to be overwritten by a full reset."""
        return jnp.zeros((num_envs, self.codec.size), jnp.uint32)

    @functools.partial(jax.jit, static_argnums=0)
    def reset(self, words: jax.Array, seeds: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Fresh episodes keyed by `PRNGKey(seed)` where `mask`; the others keep their state."""
        fresh = jax.vmap(self.env.reset, in_axes=(0, None))(jax.vmap(jax.random.PRNGKey)(seeds), self.env.params)
        state = select(mask, fresh, self.codec.unpack(words))
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def reset_with(
        self, words: jax.Array, seeds: jax.Array, mask: jax.Array, params: EnvParams
    ) -> tuple[jax.Array, jax.Array]:
        """`reset` from per-env `params` (batched `EnvParams`) where `mask`."""
        fresh = jax.vmap(self.env.reset)(jax.vmap(jax.random.PRNGKey)(seeds), params)
        return self._result(select(mask, fresh, self.codec.unpack(words)))

    def reset_episode(
        self, episode: tuple[QuadSimEnv, EnvParams] | None, words: jax.Array, seeds: jax.Array, mask: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """`reset`, or `reset_with` on the env and params of `episode_env`'s reset options where it gives any."""
        if episode is None:
            return self.reset(words, seeds, mask)
        return BatchedCore.of(episode[0], self.fields).reset_with(words, seeds, mask, episode[1])

    @functools.partial(jax.jit, static_argnums=0)
    def next_episode(self, words: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The core's next episode from each state's own key where `mask`."""
        state = self.codec.unpack(words)
        state = select(mask, jax.vmap(self.env.next_episode)(state), state)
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
        state = select(state.done, jax.vmap(self.env.next_episode)(state), stepped)
        return self._result(state)

    @functools.partial(jax.jit, static_argnums=0)
    def step_autoreset(self, words: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Same-step autoreset (the core's `step_autoreset`): `final_obs` keeps the last observation."""
        state, final_obs = jax.vmap(self.env.step_autoreset)(self.codec.unpack(words), actions)
        return self._result(state, final_obs)

    def _result(self, state: EnvState, final_obs: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
        return self.codec.pack(state), env_outputs(state, self.fields, final_obs)

    @functools.partial(jax.jit, static_argnums=0)
    def state(self, words: jax.Array) -> EnvState:
        """The unpacked (batched) `EnvState`."""
        return self.codec.unpack(words)

    def host(self, outputs: jax.Array) -> dict[str, np.ndarray]:
        """One transfer of `outputs`, split into NumPy views per field."""
        array = np.array(outputs)
        return {name: array[..., s] for name, s in self.slices.items()}


def ended(out: dict[str, np.ndarray]) -> np.ndarray:
    """(num_envs,) bool: whose step just ended an episode, from host outputs."""
    return (out["terminated"][:, 0] > 0) | (out["truncated"][:, 0] > 0)


def variant_label(env: QuadSimEnv) -> str:
    """`nonlinear-deterministic` etc. for the env's settings, with the episode length."""
    model = "nonlinear" if env.config.nonlinear else "linear"
    noise = "stochastic" if env.config.stochastic else "deterministic"
    return f"{model}-{noise}, {env.config.episode_steps} steps per episode"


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


EPISODE_OPTIONS = ("reference", "initial_state")


def episode_env(env: QuadSimEnv, options: dict[str, Any], num_envs: int) -> tuple[QuadSimEnv, EnvParams] | None:
    """The env and per-env `EnvParams` whose reset starts the episode the reset `options` ask for, or None.

    `options["reference"]` and `options["initial_state"]` are (6,) for every env or (num_envs, 6), one row per
    env, validated like the settings of the same names; they hold for that episode only.
    """
    given = {key: options[key] for key in EPISODE_OPTIONS if key in options}
    if not given:
        return None
    current = {name: np.asarray(getattr(env.params, name)) for name in PARAM_DEFAULTS}
    rows = []
    for i in range(num_envs):
        overrides = {}
        for key, value in given.items():
            array = np.asarray(value) if not isinstance(value, (str, bytes)) else None
            if array is None or array.dtype.kind not in "iuf" or array.shape not in ((6,), (num_envs, 6)):
                raise ValueError(f"options[{key!r}] must be a (6,) or ({num_envs}, 6) array of numbers; got {value!r}")
            overrides[key] = array if array.ndim == 1 else array[i]
        try:
            rows.append(make_params(**{**current, **overrides}))
        except (TypeError, ValueError) as error:
            where = f" (env {i})" if num_envs > 1 else ""
            raise ValueError(f"options{where}: {error}") from None
    settings = {"reference_mode": "constant"} if "reference" in given else {}
    if "initial_state" in given:
        settings["random_initial_attitude"] = False
    variant = env.replace(config=dataclasses.replace(env.config, **settings))
    return variant, jax.tree.map(lambda *leaves: jnp.stack(leaves), *rows)


def host_actions(actions: Any, dtype: np.dtype, low: float = -1.0, high: float = 1.0) -> np.ndarray:
    """`actions` as a `dtype` NumPy array, finite entries clipped to [low, high] in their own dtype first.

    So a finite action too large for `dtype` (1e300 in float64 for float32) clips to the bound, as any
    other large finite action does, instead of overflowing to inf in the cast, which the env would take
    for a non-finite action (0 torque). NaN and inf pass through unchanged: the env replaces them by 0.
    """
    actions = np.asarray(actions)
    if actions.dtype.kind in "iuf":
        actions = np.where(np.isfinite(actions), np.clip(actions, low, high), actions)
    return actions.astype(dtype)


def check_options(options: dict[str, Any] | None, allowed: tuple[str, ...]) -> dict[str, Any]:
    """A copy of the reset `options`; raises ValueError on keys outside `allowed`."""
    options = {} if options is None else dict(options)
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"options must only hold {list(allowed) or 'nothing'}; got {sorted(unknown)}")
    return options


def seed_words(seeds: list[int]) -> np.ndarray:
    """The seeds as uint32 words for `jax.random.PRNGKey`; raises ValueError for one that is not an int in
    [0, 2**32) (gymnasium refuses negative seeds, and a larger one would share a smaller one's key)."""
    for index, seed in enumerate(seeds):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < SEED_MODULUS:
            where = f" (entry {index})" if len(seeds) > 1 else ""
            raise ValueError(f"seed must be an int in [0, 2**32); got {seed!r}{where}")
    return np.asarray(seeds, dtype=np.uint32)


def draw_seeds(rng: np.random.Generator, count: int) -> list[int]:
    """`count` seeds drawn from `rng`."""
    return [int(s) for s in rng.integers(0, SEED_MODULUS, size=count, dtype=np.uint64)]
