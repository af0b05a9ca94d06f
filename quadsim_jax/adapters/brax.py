"""Brax `Env` adapter over `QuadSimEnv` (no physics engine underneath, like brax's `envs/fast.py`).

`BraxQuadSimEnv` exposes one core env through brax's `reset(rng)` / `step(state, action)` interface, with the
core `EnvState` as the `pipeline_state`. `wrap_for_training` is a drop-in `wrap_env_fn` for brax's trainers:
it vmaps the env and auto-resets finished episodes into genuinely new ones (new reference, new randomised
parameters) through `QuadSimEnv.next_episode`, where brax's default wrapper would restore each env's first
state forever. Time limits come from the core env and reach brax as `state.info["truncation"]`.

The recipe for brax's own trainers (this package's settings, training env and networks) is
`quadsim_jax.agents.brax_recipe`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from quadsim_jax import _brax_compat  # noqa: F401  (imported before brax)
from quadsim_jax.env import EnvState, QuadSimEnv, make, select

# isort: split
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers.training import VmapWrapper

BACKEND = "quadsim"


class BraxQuadSimEnv(Env):
    """One QuadSim env as a brax `Env`; `pipeline_state` is the core `EnvState`, `done` is a float."""

    def __init__(self, env: QuadSimEnv):
        self.core = env

    def reset(self, rng: jax.Array) -> State:
        """Starts an episode from the core env's reset."""
        return _to_brax(self.core.reset(rng), info={"truncation": jnp.zeros(())})

    def step(self, state: State, action: jax.Array) -> State:
        """One core step (no reset); `info["truncation"]` is 1 where the time limit ended the episode."""
        core = self.core.step(state.pipeline_state, action)
        info = {**state.info, "truncation": core.truncated.astype(core.reward.dtype)}
        return _to_brax(core, info=info, metrics=state.metrics)

    @property
    def observation_size(self) -> int:
        """Length of the observation vector."""
        return self.core.observation_size

    @property
    def action_size(self) -> int:
        """Length of the action vector."""
        return self.core.action_size

    @property
    def backend(self) -> str:
        """No brax physics pipeline: the dynamics are QuadSim's own."""
        return BACKEND

    @property
    def episode_length(self) -> int:
        """Env steps in one episode."""
        return self.core.config.episode_steps


def _to_brax(core: EnvState, info: dict, metrics: dict | None = None) -> State:
    dtype = core.reward.dtype
    return State(
        pipeline_state=core,
        obs=core.obs,
        reward=core.reward,
        done=core.done.astype(dtype),
        metrics={} if metrics is None else metrics,
        info=info,
    )


class AutoResetWrapper(Wrapper):
    """Vmapped auto-reset into a new episode drawn by `QuadSimEnv.next_episode`, with brax's episode info.

    Wraps a batched (vmapped) `BraxQuadSimEnv`. On done, the returned state is the first state of the next
    episode while `reward`, `done` and `info["truncation"]` stay those of the finished step and
    `info["final_obs"]` keeps its last observation. `info` also carries brax's `steps`, `episode_done` and
    `episode_metrics` (`sum_reward`, `length`) so PPO's and the evaluator's bookkeeping work unchanged.
    """

    def reset(self, rng: jax.Array) -> State:
        """Resets every env of the batch."""
        state = self.env.reset(rng)
        zeros = jnp.zeros(rng.shape[:-1], state.reward.dtype)
        info = {
            **state.info,
            "steps": zeros,
            "truncation": zeros,
            "episode_done": zeros,
            "episode_metrics": {"sum_reward": zeros, "length": zeros},
            "final_obs": state.obs,
        }
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """Steps every env and starts a new episode where one ended."""
        info = dict(state.info)
        prev_done = info["episode_done"]
        nstate = self.env.step(state.replace(info={}), action)
        done = nstate.done
        core = self.unwrapped.core
        fresh = jax.vmap(core.next_episode)(nstate.pipeline_state)
        pipeline_state = select(done > 0, fresh, nstate.pipeline_state)
        steps = info["steps"] * (1 - state.done) + 1
        metrics = info["episode_metrics"]
        episode_metrics = {
            "sum_reward": metrics["sum_reward"] * (1 - prev_done) + nstate.reward,
            "length": metrics["length"] * (1 - prev_done) + 1,
        }
        info.update(
            steps=steps,
            truncation=nstate.info["truncation"],
            episode_done=done,
            episode_metrics=episode_metrics,
            final_obs=nstate.obs,
        )
        return nstate.replace(pipeline_state=pipeline_state, obs=pipeline_state.obs, info=info)


def wrap_for_training(
    env: Env,
    episode_length: int | None = None,
    action_repeat: int = 1,
    randomization_fn: Callable[..., Any] | None = None,
) -> Wrapper:
    """brax `wrap_env_fn`: vmaps `env` and adds the new-episode auto-reset; the episode length is the core's."""
    base = env.unwrapped
    if not isinstance(base, BraxQuadSimEnv):
        raise ValueError(f"env must wrap a BraxQuadSimEnv; got {type(base).__name__}")
    if episode_length is not None and episode_length != base.episode_length:
        raise ValueError(
            f"episode_length must equal the env's (t_end - t_start) * control_freq = {base.episode_length} "
            f"steps (set t_end or control_freq to change it); got {episode_length}"
        )
    if action_repeat != 1:
        raise ValueError(
            f"action_repeat must be 1 (the env's sim_freq/control_freq sets the hold); got {action_repeat}"
        )
    if randomization_fn is not None:
        raise ValueError(
            "randomization_fn must be None: randomise physics with the env settings "
            "inertia_randomization and motor_randomization"
        )
    return AutoResetWrapper(VmapWrapper(env))


def make_brax_env(**kwargs: Any) -> BraxQuadSimEnv:
    """`quadsim_jax.make(**kwargs)` as a brax `Env`."""
    return BraxQuadSimEnv(make(**kwargs))
