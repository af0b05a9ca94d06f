"""Policies and jitted rollouts that record the trajectory ("history") of an episode."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from quadsim_jax.env import EnvState, QuadSimEnv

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


@functools.partial(jax.jit, static_argnames=("policy", "num_envs", "num_steps", "chunk_size"))
def batched_rollout(
    env: QuadSimEnv,
    policy: Policy,
    key: jax.Array,
    num_envs: int,
    num_steps: int | None = None,
    chunk_size: int | None = None,
) -> tuple[Trajectory, EnvState]:
    """`rollout` over `num_envs` independent envs, one key each, in a single jitted call.

    With `chunk_size`, the envs run `chunk_size` at a time (`lax.map`), each chunk's whole rollout before the
    next: on a CPU, a chunk of a few thousand envs keeps its arrays in cache. Same results either way.
    """
    keys = jax.random.split(key, num_envs)
    batch = jax.vmap(lambda k: rollout(env, policy, k, num_steps))
    if chunk_size is None or chunk_size >= num_envs:
        return batch(keys)
    return chunked(batch, keys, chunk_size)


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
