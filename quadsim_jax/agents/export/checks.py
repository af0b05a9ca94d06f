"""What an exported policy is checked with: a host function as a `quadsim_jax.Policy`, and the robust battery's
observations."""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax.agents import checkpoint as checkpoint_lib
from quadsim_jax.env import ACTION_SIZE


def host_policy(act):
    """A `quadsim_jax.Policy` that calls `act(obs) -> action` on the host (`jax.pure_callback`): a C or ONNX policy
    driving the jitted env."""
    from quadsim_jax.rollout import stateless

    def apply(obs: jax.Array) -> jax.Array:
        result = jax.ShapeDtypeStruct(obs.shape[:-1] + (ACTION_SIZE,), jnp.float32)
        action = jax.pure_callback(lambda o: np.asarray(act(np.asarray(o)), np.float32), result, obs)
        return action.astype(obs.dtype)

    return stateless(apply)


def battery_observations(policy, count: int = 10_000, seed: int = 0) -> np.ndarray:
    """(count, observation) float32 observations that `policy` (a `quadsim_jax.Policy`, a factory `env -> Policy`
    such as a classical controller, or a checkpoint path) meets on the robust battery (random references, initial
    attitudes and noise, every variant): what an exported policy is checked on."""
    from quadsim_jax import evaluation
    from quadsim_jax.variants import NAMES

    if isinstance(policy, (str, pathlib.Path)):
        policy = checkpoint_lib.load_policy(policy)
    steps = int(evaluation.robust_envs(NAMES[:1])[NAMES[0]].config.episode_steps) + 1
    episodes = max(2, -(-count // (steps * len(NAMES))))
    results = evaluation.evaluate_robust(policy, jax.random.PRNGKey(seed), episodes)
    arrays = [np.asarray(r.trajectory.obs) for r in results.values()]
    obs = np.concatenate([a.reshape(-1, a.shape[-1]) for a in arrays])
    return obs[np.random.default_rng(seed).permutation(len(obs))[:count]].astype(np.float32)
