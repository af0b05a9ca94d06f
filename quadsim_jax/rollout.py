"""Policies and jitted rollouts that record the trajectory ("history") of an episode."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import Mesh, PartitionSpec

from quadsim_jax import memory
from quadsim_jax.env import EnvState, QuadSimEnv
from quadsim_jax.validation import require

PolicyState = Any


class Policy(NamedTuple):
    """A controller or agent: `init(key)` makes its state, `apply(state, obs) -> (action, state)`.

    Actions are normalised to [-1, 1]^3. Stateless policies carry an empty state.
    """

    init: Callable[[jax.Array], PolicyState]
    apply: Callable[[PolicyState, jax.Array], tuple[jax.Array, PolicyState]]


def stateless(fn: Callable[[jax.Array], jax.Array]) -> Policy:
    """Wraps `fn(obs) -> action` as a `Policy`."""
    return Policy(init=lambda key: (), apply=lambda state, obs: (fn(obs), state))


def from_inference(inference: Callable[[jax.Array, jax.Array], tuple[jax.Array, Any]], deterministic: bool) -> Policy:
    """Wraps brax's `inference(obs, key) -> (action, extras)` as a `Policy`.

    Deterministic: the key is unused (the mean action). Stochastic: each step draws its noise from a key the
    policy state carries, seeded by `Policy.init`.
    """
    if deterministic:
        return stateless(lambda obs: inference(obs, jax.random.PRNGKey(0))[0])

    def apply(key, obs):
        key, sample = jax.random.split(key)
        return inference(obs, sample)[0], key

    return Policy(init=lambda key: key, apply=apply)


@struct.dataclass
class Trajectory:
    """An episode's history; time-indexed fields have T + 1 entries (t = 0 included), step fields T."""

    time: jax.Array  # (T + 1,) s
    x: jax.Array  # (T + 1, 6) noise-free state
    x_measured: jax.Array  # (T + 1, 6) measured state
    reference: jax.Array  # (T + 1, 6)
    obs: jax.Array  # (T + 1, 6)
    action: jax.Array  # (T, 3) normalised action the policy returned
    torque: jax.Array  # (T, 3) torque realised, N m
    reward: jax.Array  # (T,)
    terminated: jax.Array  # (T,) bool
    truncated: jax.Array  # (T,) bool

    @property
    def total_reward(self) -> jax.Array:
        """Sum of the rewards over the steps (up to the first termination)."""
        ended_before = jnp.cumsum(self.terminated, axis=-1) - self.terminated
        return jnp.sum(jnp.where(ended_before == 0, self.reward, 0.0), axis=-1)


def rollout(
    env: QuadSimEnv,
    policy: Policy,
    key: jax.Array,
    num_steps: int | None = None,
    state: EnvState | None = None,
) -> tuple[Trajectory, EnvState]:
    """Runs `policy` for `num_steps` env steps (default: one episode) from `state` or a reset.

    Pure and jittable (with `num_steps` static); vmap over `key` for a batch.
    """
    num_steps = env.config.episode_steps if num_steps is None else num_steps
    k_env, k_policy = jax.random.split(key)
    state = env.reset(k_env) if state is None else state
    policy_state = policy.init(k_policy)

    def body(carry, _):
        env_state, pstate = carry
        action, pstate = policy.apply(pstate, env_state.obs)
        env_state = env.step(env_state, action)
        record = (env_state.time, env_state.x, env_state.x_measured, env_state.reference, env_state.obs)
        return (env_state, pstate), (
            record,
            action,
            env_state.torque,
            env_state.reward,
            env_state.terminated,
            env_state.truncated,
        )

    first = (state.time, state.x, state.x_measured, state.reference, state.obs)
    (final, _), (records, action, torque, reward, terminated, truncated) = jax.lax.scan(
        body, (state, policy_state), None, length=num_steps
    )
    series = [jnp.concatenate([f[None], r], axis=0) for f, r in zip(first, records)]
    trajectory = Trajectory(
        *series, action=action, torque=torque, reward=reward, terminated=terminated, truncated=truncated
    )
    return trajectory, final


CPU_CHUNK_SIZE = 4096  # envs per chunk on a CPU device: a chunk's state stays in a core's L2 cache
_STATIC = ("policy", "num_envs", "num_steps", "chunk_size")


@functools.partial(jax.jit, static_argnames=_STATIC)
def batched_rollout(
    env: QuadSimEnv,
    policy: Policy,
    key: jax.Array,
    num_envs: int,
    num_steps: int | None = None,
    chunk_size: int | str | None = "auto",
) -> tuple[Trajectory, EnvState]:
    """`rollout` over `num_envs` independent envs, one key each (`split(key, num_envs)`), in one jitted call.

    The envs are split over all local devices (`shard_map`), and on a CPU each device runs them
    `chunk_size` at a time (`lax.map`), each chunk's whole rollout before the next ("auto": `CPU_CHUNK_SIZE`
    on a CPU, no chunks elsewhere; None: no chunks). Same results either way, to float rounding.
    """
    _check_batch(env, num_envs, num_steps, recorded=True)
    return _over_envs(lambda k: rollout(env, policy, k, num_steps), key, num_envs, chunk_size)


@functools.partial(jax.jit, static_argnames=_STATIC)
def batched_returns(
    env: QuadSimEnv,
    policy: Policy,
    key: jax.Array,
    num_envs: int,
    num_steps: int | None = None,
    chunk_size: int | str | None = "auto",
) -> tuple[jax.Array, EnvState]:
    """(num_envs,) total rewards (up to each env's first termination) and final states, without recording
    the history: `batched_rollout`'s envs, devices and chunks, for evaluation and throughput."""
    _check_batch(env, num_envs, num_steps, recorded=False)

    def one(k):
        num = env.config.episode_steps if num_steps is None else num_steps
        k_env, k_policy = jax.random.split(k)
        state, pstate = env.reset(k_env), policy.init(k_policy)

        def body(carry, _):
            s, ps, total, alive = carry
            action, ps = policy.apply(ps, s.obs)
            s = env.step(s, action)
            return (s, ps, total + jnp.where(alive, s.reward, 0.0), alive & ~s.terminated), None

        start = (state, pstate, jnp.zeros((), state.reward.dtype), jnp.ones((), bool))
        final, _, total, _ = jax.lax.scan(body, start, None, length=num)[0]
        return total, final

    return _over_envs(one, key, num_envs, chunk_size)


def _check_batch(env: QuadSimEnv, num_envs: Any, num_steps: Any, recorded: bool) -> None:
    """Raises ValueError (at trace time) for a batch size or episode length that is not a positive int, or a
    batch whose states (and, `recorded`, histories) cannot fit in memory."""

    def positive(value: Any) -> bool:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1

    require(positive(num_envs), "num_envs", "a positive int", num_envs)
    require(num_steps is None or positive(num_steps), "num_steps", "a positive int or None", num_steps)
    key = jax.random.PRNGKey(0)
    per_env = memory.tree_bytes(jax.eval_shape(env.reset, key))  # the final states
    if recorded:  # and each step's record (half a one-step trajectory's first and last)
        one_step = jax.eval_shape(lambda k: rollout(env, stateless(lambda obs: jnp.zeros(3)), k, 1)[0], key)
        steps = env.config.episode_steps if num_steps is None else int(num_steps)
        per_env += steps * memory.tree_bytes(one_step) // 2
    memory.check_fits(int(num_envs) * per_env, f"a batch of {num_envs:,d} envs", "run fewer envs per call")


def _over_envs(one: Callable[[jax.Array], Any], key: jax.Array, num_envs: int, chunk_size) -> Any:
    """`vmap(one)` over `split(key, num_envs)`, sharded over the local devices and chunked per device."""
    devices = jax.local_devices()
    if chunk_size == "auto":
        chunk_size = CPU_CHUNK_SIZE if devices[0].platform == "cpu" else None
    elif chunk_size is not None and (not isinstance(chunk_size, int) or chunk_size < 1):
        raise ValueError(f'chunk_size must be a positive int, None or "auto"; got {chunk_size!r}')
    batch = jax.vmap(one)

    def local(keys):
        n = keys.shape[0]
        return batch(keys) if chunk_size is None or chunk_size >= n else chunked(batch, keys, chunk_size)

    keys = jax.random.split(key, num_envs)
    if len(devices) == 1:
        return local(keys)
    padded = -num_envs % len(devices)  # every device gets as many envs; the padding is dropped after
    keys = jnp.concatenate([keys, keys[:padded]]) if padded else keys
    mesh = Mesh(np.array(devices), ("envs",))
    spec = PartitionSpec("envs")
    # No collectives: each device's envs are independent (check_vma off: constants in the loop carries).
    out = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)(keys)
    return jax.tree.map(lambda x: x[:num_envs], out) if padded else out


def chunked(fn: Callable[[Any], Any], xs: Any, chunk_size: int) -> Any:
    """`fn(xs)` for a batched `fn`, run on `chunk_size` rows of `xs` at a time (`lax.map`) plus the remainder.

    Like `lax.map(..., batch_size=...)`, which cannot reshape zero-size leaves back (an `EnvState` without
    action delay holds a (0, 3) queue).
    """
    n = jax.tree.leaves(xs)[0].shape[0]
    full = n // chunk_size * chunk_size
    rows = jax.tree.map(lambda x: x[:full].reshape((full // chunk_size, chunk_size) + x.shape[1:]), xs)
    out = jax.tree.map(lambda y: y.reshape((full,) + y.shape[2:]), jax.lax.map(fn, rows))
    if full == n:
        return out
    rest = fn(jax.tree.map(lambda x: x[full:], xs))
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), out, rest)
