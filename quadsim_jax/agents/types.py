"""The shapes shared by the trainers, the driver, checkpoints and snapshots: plain NamedTuples, no JAX or brax."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    import jax

DEVICE_AXIS = "devices"


class AgentParams(NamedTuple):
    """A checkpoint's params: the observation normaliser's statistics, the policy's and (PPO's) the value net's."""

    normalizer: Any  # brax RunningStatisticsState of (observation_size,) arrays
    policy: Any
    value: Any = None  # PPO's value network (for resuming); None for SAC and APG

    @classmethod
    def of(cls, stored) -> AgentParams:
        """The params of a stored tuple `(normalizer, policy[, value])`."""
        return cls(*stored)

    def stored(self) -> tuple:
        """The tuple a checkpoint stores: `(normalizer, policy[, value])`."""
        return tuple(p for p in self if p is not None)


class Trainer(NamedTuple):
    """Pure functions of one seed on one device; `update` and `init` call collectives over `DEVICE_AXIS`."""

    init: Callable[[jax.Array, jax.Array, AgentParams | None], Any]  # (seed key, device index, start params) -> state
    update: Callable[[Any], tuple[Any, dict[str, jax.Array]]]  # one training step
    evaluate: Callable[[Any, jax.Array], jax.Array]  # (state, key) -> (num_eval_envs,) total rewards
    params: Callable[[Any], AgentParams]  # state -> the checkpoint's params


class Schedule(NamedTuple):
    """How many updates `train` runs: `num_epochs` epochs of `updates_per_eval` updates, each `steps_per_update`
    env steps per seed, with an evaluation before the first epoch and after each; `init` takes `initial_steps`."""

    num_epochs: int
    updates_per_eval: int
    steps_per_update: int
    initial_steps: int = 0  # env steps of `init` (SAC's replay prefill)

    @classmethod
    def of(cls, config) -> Schedule:
        """The schedule of a `quadsim_jax.agents.configs` config."""
        return cls(config.num_epochs, config.updates_per_eval, config.steps_per_update, config.initial_steps)


class Snapshot(NamedTuple):
    """All `train` needs to go on after `epochs` epochs, as host arrays: a killed run resumes from one, to the bit."""

    epochs: int
    states: list[Any]  # the training states' leaves, each (devices, seeds, ...)
    best: list[Any]  # the best-evaluated params' leaves, each (seeds, ...)
    best_reward: list[float]
    best_steps: list[int]
    history: list[dict[str, Any]]


class TrainResult(NamedTuple):
    """What `train` returns: per seed, the final and the best-evaluated checkpoint params."""

    params: list[AgentParams]
    best_params: list[AgentParams]  # the params of each seed's best mean evaluation reward
    best_steps: list[int]  # env steps at which each seed's best params were evaluated
    history: list[dict[str, Any]]  # one entry per evaluation: env_steps, wall_s, eval_rewards (seeds, episodes), ...
    diverged: list[int | None] | None = None  # per seed, the env steps by which its params turned non-finite
