"""PPO's hyperparameters under brax's names, validated for a device count, and the step counts they imply."""

from __future__ import annotations

import dataclasses
import math

LR_SCHEDULES = ("NONE", "ADAPTIVE_KL")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters (brax's names); `validate` raises ValueError naming a bad field."""

    num_timesteps: int = 2_000_000
    num_envs: int = 256
    learning_rate: float = 3e-3
    discounting: float = 0.99
    reward_scaling: float = 10.0
    normalize_observations: bool = True
    num_evals: int = 6
    num_eval_envs: int = 32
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
    max_devices_per_host: int = 0  # 0: every local device
    deterministic_eval: bool = True

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        for name in (
            "num_timesteps",
            "num_envs",
            "num_evals",
            "num_eval_envs",
            "unroll_length",
            "batch_size",
            "num_minibatches",
            "num_updates_per_batch",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1; got {getattr(self, name)}")
        if self.learning_rate_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"learning_rate_schedule must be one of {LR_SCHEDULES}; got {self.learning_rate_schedule!r}"
            )
        for name in ("learning_rate", "desired_kl"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)}")
        if self.max_grad_norm < 0 or self.max_devices_per_host < 0:
            raise ValueError("max_grad_norm and max_devices_per_host must be >= 0 (0: off / all devices)")
        if self.num_envs % devices or self.batch_size % devices:
            raise ValueError(
                f"num_envs and batch_size must be multiples of the {devices} devices; got {self.num_envs}, "
                f"{self.batch_size}"
            )
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(
                f"batch_size * num_minibatches must be a multiple of num_envs={self.num_envs}; "
                f"got {self.batch_size} * {self.num_minibatches}"
            )

    @property
    def steps_per_update(self) -> int:
        """Env steps of one training step (one batch of rollouts and its SGD epochs), per seed."""
        return self.batch_size * self.num_minibatches * self.unroll_length

    @property
    def updates_per_eval(self) -> int:
        """Training steps between two evaluations, as brax counts them."""
        return math.ceil(self.num_timesteps / (max(self.num_evals - 1, 1) * self.steps_per_update))

    @property
    def num_epochs(self) -> int:
        """Evaluation intervals after the first evaluation."""
        return max(self.num_evals - 1, 1)

    @property
    def total_steps(self) -> int:
        """Env steps `train` runs per seed: `num_timesteps` rounded up to whole training steps."""
        return self.num_epochs * self.updates_per_eval * self.steps_per_update
