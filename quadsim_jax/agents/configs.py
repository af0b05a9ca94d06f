"""The trainers' hyperparameters under brax's names, validated for a device count, and the counts they imply.

Every config is a frozen dataclass whose `validate(devices)` raises ValueError naming the bad field, and whose
schedule (`num_epochs` epochs of `updates_per_eval` updates of `steps_per_update` env steps each, after
`initial_steps`) is what `quadsim_jax.agents.driver.train` runs. JAX-free, so the CLI parses flags without it.
"""

from __future__ import annotations

import dataclasses
import math

LR_SCHEDULES = ("NONE", "ADAPTIVE_KL")


@dataclasses.dataclass(frozen=True)
class TrainerConfig:
    """The fields every trainer shares; each subclass sets its own defaults for the first three."""

    num_timesteps: int = 1
    num_envs: int = 1
    learning_rate: float = 1e-3
    normalize_observations: bool = True
    num_evals: int = 6
    num_eval_envs: int = 32
    max_devices_per_host: int = 0  # 0: every local device
    deterministic_eval: bool = True

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        for name in self._at_least_one():
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1; got {getattr(self, name)}")
        for name in self._positive():
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)}")
        for name in self._fractions():
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1]; got {getattr(self, name)}")
        if self.max_devices_per_host < 0:
            raise ValueError(f"max_devices_per_host must be >= 0 (0: all devices); got {self.max_devices_per_host}")
        if self.num_envs % devices:
            raise ValueError(f"num_envs must be a multiple of the {devices} devices; got {self.num_envs}")

    def _at_least_one(self) -> tuple[str, ...]:
        return "num_timesteps", "num_envs", "num_evals", "num_eval_envs"

    def _positive(self) -> tuple[str, ...]:
        return ("learning_rate",)

    def _fractions(self) -> tuple[str, ...]:
        return ()

    @property
    def num_epochs(self) -> int:
        """Evaluation intervals after the first evaluation."""
        return max(self.num_evals - 1, 1)

    @property
    def initial_steps(self) -> int:
        """Env steps the trainer's `init` takes (none but SAC's replay prefill)."""
        return 0

    @property
    def total_steps(self) -> int:
        """Env steps `train` runs per seed."""
        return self.initial_steps + self.num_epochs * self.updates_per_eval * self.steps_per_update

    @property
    def steps_per_update(self) -> int:
        raise NotImplementedError

    @property
    def updates_per_eval(self) -> int:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class PPOConfig(TrainerConfig):
    """PPO: rollouts of `unroll_length` steps, then epochs of minibatch SGD on the clipped surrogate."""

    num_timesteps: int = 2_000_000
    num_envs: int = 256
    learning_rate: float = 3e-3
    discounting: float = 0.99
    reward_scaling: float = 10.0
    unroll_length: int = 10
    batch_size: int = 128
    num_minibatches: int = 16
    num_updates_per_batch: int = 8
    entropy_cost: float = 5e-3
    clipping_epsilon: float = 0.3
    gae_lambda: float = 0.95
    max_grad_norm: float = 1.0  # 0 turns clipping off
    learning_rate_schedule: str = "NONE"
    desired_kl: float = 0.01
    learning_rate_schedule_min_lr: float = 1e-5
    learning_rate_schedule_max_lr: float = 1e-2

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        super().validate(devices)
        if self.learning_rate_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"learning_rate_schedule must be one of {LR_SCHEDULES}; got {self.learning_rate_schedule!r}"
            )
        if self.max_grad_norm < 0:
            raise ValueError(f"max_grad_norm must be >= 0 (0: off); got {self.max_grad_norm}")
        if self.batch_size % devices:
            raise ValueError(f"batch_size must be a multiple of the {devices} devices; got {self.batch_size}")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(
                f"batch_size * num_minibatches must be a multiple of num_envs={self.num_envs}; "
                f"got {self.batch_size} * {self.num_minibatches}"
            )

    def _at_least_one(self) -> tuple[str, ...]:
        return (*super()._at_least_one(), "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch")

    def _positive(self) -> tuple[str, ...]:
        return (*super()._positive(), "desired_kl")

    @property
    def steps_per_update(self) -> int:
        """Env steps of one training step (one batch of rollouts and its SGD epochs), per seed."""
        return self.batch_size * self.num_minibatches * self.unroll_length

    @property
    def updates_per_eval(self) -> int:
        """Training steps between two evaluations, as brax counts them."""
        return math.ceil(self.num_timesteps / (self.num_epochs * self.steps_per_update))


@dataclasses.dataclass(frozen=True)
class SACConfig(TrainerConfig):
    """SAC: a replay prefill, then per update one step of every env and `grad_updates_per_step` gradient steps."""

    num_timesteps: int = 500_000
    num_envs: int = 128
    learning_rate: float = 1e-3
    alpha_learning_rate: float = 3e-4
    target_entropy: float = -1.5  # of the 3-action policy; brax's -0.5 per action
    discounting: float = 0.98
    reward_scaling: float = 10.0
    batch_size: int = 256
    grad_updates_per_step: int = 8
    tau: float = 0.005
    min_replay_size: int = 8192
    max_replay_size: int = 1 << 20

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        super().validate(devices)
        if self.prefill_steps >= self.num_timesteps:
            raise ValueError(
                f"min_replay_size must leave env steps to train on: its prefill takes {self.prefill_steps} of "
                f"num_timesteps={self.num_timesteps}"
            )
        if self.max_replay_size < self.prefill_steps + self.num_envs:
            raise ValueError(
                f"max_replay_size must hold the prefill and one more step ({self.prefill_steps + self.num_envs}); "
                f"got {self.max_replay_size}"
            )
        if not math.isfinite(self.target_entropy):
            raise ValueError(f"target_entropy must be finite; got {self.target_entropy}")
        if (self.batch_size * self.grad_updates_per_step) % devices:
            raise ValueError(
                f"batch_size * grad_updates_per_step must be a multiple of the {devices} devices; got "
                f"{self.batch_size} * {self.grad_updates_per_step}"
            )

    def _at_least_one(self) -> tuple[str, ...]:
        return (*super()._at_least_one(), "batch_size", "grad_updates_per_step", "min_replay_size")

    def _positive(self) -> tuple[str, ...]:
        return (*super()._positive(), "alpha_learning_rate", "reward_scaling")

    def _fractions(self) -> tuple[str, ...]:
        return "discounting", "tau"

    @property
    def prefill_steps(self) -> int:
        """Env steps collected before learning starts: `min_replay_size` rounded up to whole steps of every env."""
        return math.ceil(self.min_replay_size / self.num_envs) * self.num_envs

    @property
    def initial_steps(self) -> int:
        """The replay prefill."""
        return self.prefill_steps

    @property
    def steps_per_update(self) -> int:
        """Env steps of one update: one step of every env."""
        return self.num_envs

    @property
    def updates_per_eval(self) -> int:
        """Updates between two evaluations, as brax's SAC counts them."""
        return math.ceil((self.num_timesteps - self.prefill_steps) / (self.num_epochs * self.num_envs))

    @property
    def replay_capacity(self) -> int:
        """Transitions the replay buffer holds (all devices together): never more than the run collects."""
        return min(self.max_replay_size, self.total_steps)


@dataclasses.dataclass(frozen=True)
class APGConfig(TrainerConfig):
    """APG: per update, the mean reward of a `horizon_length`-step rollout differentiated through the simulator."""

    num_timesteps: int = 300_000
    num_envs: int = 64
    learning_rate: float = 3e-3
    horizon_length: int = 32
    max_gradient_norm: float = 0.3
    use_schedule: bool = True
    schedule_decay: float = 0.997
    adam_b1: float = 0.7
    adam_b2: float = 0.95

    def _at_least_one(self) -> tuple[str, ...]:
        return (*super()._at_least_one(), "horizon_length")

    def _positive(self) -> tuple[str, ...]:
        return (*super()._positive(), "max_gradient_norm")

    def _fractions(self) -> tuple[str, ...]:
        return "schedule_decay", "adam_b1", "adam_b2"

    @property
    def steps_per_update(self) -> int:
        """Env steps of one update (one differentiated horizon of every env), per seed."""
        return self.num_envs * self.horizon_length

    @property
    def updates_per_eval(self) -> int:
        """Updates between two evaluations, as brax's APG counts them (its `policy_updates` split evenly)."""
        policy_updates = max(1, math.ceil(self.num_timesteps / self.steps_per_update))
        return max(1, round(policy_updates / self.num_epochs))
