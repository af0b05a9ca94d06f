"""The trainers' hyperparameters under brax's names, each with its help text, validated for a device count, and
the schedule they imply (`num_epochs` epochs of `updates_per_eval` updates of `steps_per_update` env steps, after
`initial_steps`), which `quadsim_jax.agents.driver.train` runs. A section of `quadsim_jax.agents.configs.RunConfig`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

LR_SCHEDULES = ("NONE", "ADAPTIVE_KL")
MAX_STEPS = 2**31 - 1  # env steps per seed: the trainers count them in int32
MAX_SCALE = 1e6  # the largest learning rate or reward scaling accepted
BUDGET_TOLERANCE = 0.05  # how far the whole updates a run trains may be from its num_timesteps


def setting(default: Any, help: str, **metadata: Any) -> Any:
    """A dataclass field with its default, help text and any further metadata (`choices`)."""
    return dataclasses.field(default=default, metadata={"help": help, **metadata})


def help_text(field: dataclasses.Field) -> str:
    """A config field's help text ('' where it has none)."""
    return field.metadata.get("help", "")


def _timesteps(default: int, note: str = "") -> Any:
    return setting(default, f"env steps to train for (per seed{note})")


def _num_envs(default: int) -> Any:
    return setting(default, "parallel training envs per seed (split across local devices)")


def _num_evals(default: int, note: str = "") -> Any:
    return setting(default, f"evaluations (progress lines) over the run, the first before training{note}")


def _learning_rate(default: float, note: str = "") -> Any:
    return setting(default, f"Adam learning rate{note}")


def _final_learning_rate() -> Any:
    return setting(1.0, "the learning rate at the end, as a fraction of --learning-rate (a linear decay; 1: constant)")


def _learning_rate_warmup() -> Any:
    return setting(0.0, "share of the gradient steps over which the learning rate rises linearly from 0 (0: none)")


def check_warmup(section: Any) -> None:
    """Raises ValueError unless `learning_rate_warmup` is in [0, 1)."""
    if not 0.0 <= section.learning_rate_warmup < 1.0:
        raise ValueError(f"learning_rate_warmup must be in [0, 1); got {section.learning_rate_warmup}")


def check_choices(section: Any) -> None:
    """Raises ValueError for a field outside its `choices` metadata."""
    for field in dataclasses.fields(section):
        choices = field.metadata.get("choices")
        if choices and getattr(section, field.name) not in choices:
            raise ValueError(f"{field.name} must be one of {', '.join(choices)}; got {getattr(section, field.name)!r}")


@dataclasses.dataclass(frozen=True)
class TrainerConfig:
    """The fields every trainer shares; each subclass sets its own defaults for the first three."""

    ALGO: ClassVar[str] = ""

    num_timesteps: int = _timesteps(1)
    num_envs: int = _num_envs(1)
    learning_rate: float = _learning_rate(1e-3)
    normalize_observations: bool = setting(True, "running mean/std observation normaliser (saved with the policy)")
    num_evals: int = _num_evals(6)
    num_eval_envs: int = setting(32, "episodes of the validation battery per evaluation during training")
    max_devices_per_host: int = setting(0, "use at most this many local devices (0: all)")
    deterministic_eval: bool = setting(True, "evaluate the policy's mean action")

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{field.name} must be finite; got {value}")
        for name in self._at_least_one():
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1; got {getattr(self, name)}")
        for name in self._positive():
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive; got {getattr(self, name)}")
        for name in self._fractions():
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1]; got {getattr(self, name)}")
        for name in ("reward_scaling", "learning_rate"):  # beyond these, float32 training overflows at once
            if getattr(self, name, 0.0) > MAX_SCALE:
                raise ValueError(f"{name} must be at most {MAX_SCALE:g}; got {getattr(self, name)}")
        check_choices(self)
        if self.total_steps > MAX_STEPS:
            raise ValueError(
                f"num_timesteps must train at most {MAX_STEPS:,d} env steps per seed (its step counter is int32); "
                f"got {self.num_timesteps:,d}"
            )
        planned = self.total_steps
        if abs(planned - self.num_timesteps) > BUDGET_TOLERANCE * self.num_timesteps:
            unit = self.num_epochs * self.steps_per_update
            raise ValueError(
                f"num_timesteps {self.num_timesteps:,d} would train {planned:,d} env steps: training runs whole "
                f"updates, {self.num_epochs} evaluation interval(s) of updates of {self.steps_per_update:,d} steps, "
                f"so give a num_timesteps within {BUDGET_TOLERANCE:.0%} of a multiple of {unit:,d} "
                "(or fewer num_evals, or smaller updates)"
            )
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

    def devices_used(self, available: int) -> int:
        """How many of `available` local devices a run uses: all, or at most `max_devices_per_host`."""
        return min(available, self.max_devices_per_host) if self.max_devices_per_host else available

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

    ALGO: ClassVar[str] = "ppo"

    num_timesteps: int = _timesteps(2_000_000)
    num_envs: int = _num_envs(256)
    learning_rate: float = _learning_rate(3e-3, " (the start of the schedule)")
    final_learning_rate: float = _final_learning_rate()
    learning_rate_warmup: float = _learning_rate_warmup()
    discounting: float = setting(0.99, "discount factor per control step (50 Hz: 0.99 looks ~2 s ahead)")
    reward_scaling: float = setting(10.0, "factor on the reward seen by the learner")
    unroll_length: int = setting(10, "steps per env per rollout before an update")
    batch_size: int = setting(128, "sequences per minibatch")
    num_minibatches: int = setting(16, "minibatches per update epoch")
    num_updates_per_batch: int = setting(8, "epochs of SGD over each batch of rollouts")
    entropy_cost: float = setting(5e-3, "entropy bonus weight")
    clipping_epsilon: float = setting(0.2, "PPO ratio clipping")
    gae_lambda: float = setting(0.95, "GAE lambda")
    max_grad_norm: float = setting(1.0, "global gradient-norm clip (0: off)")
    learning_rate_schedule: str = setting(
        "NONE", "ADAPTIVE_KL: brax adapts the lr toward desired_kl", choices=LR_SCHEDULES
    )
    normalizer_freeze_after: float = setting(
        0.2, "share of the run's env steps after which the observation normaliser stops learning (1: never, as brax)"
    )
    target_kl: float = setting(
        0.0,
        "stop an update's SGD once a minibatch's KL to the rollout policy exceeds 1.5 x this, as SB3's target_kl "
        "(0: off)",
    )
    desired_kl: float = setting(0.01, "target KL per minibatch for the ADAPTIVE_KL schedule")
    learning_rate_schedule_min_lr: float = setting(1e-5, "lower lr bound of ADAPTIVE_KL")
    learning_rate_schedule_max_lr: float = setting(1e-2, "upper lr bound of ADAPTIVE_KL")

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        super().validate(devices)
        check_warmup(self)
        if self.max_grad_norm < 0:
            raise ValueError(f"max_grad_norm must be >= 0 (0: off); got {self.max_grad_norm}")
        if self.entropy_cost < 0:
            raise ValueError(f"entropy_cost must be >= 0; got {self.entropy_cost}")
        if self.target_kl < 0:
            raise ValueError(f"target_kl must be >= 0 (0: off); got {self.target_kl}")
        for name, plain in (("final_learning_rate", 1.0), ("learning_rate_warmup", 0.0)):
            if self.learning_rate_schedule == "ADAPTIVE_KL" and getattr(self, name) != plain:
                raise ValueError(
                    f"{name} must be {plain:g} with learning_rate_schedule ADAPTIVE_KL (which sets the rate itself); "
                    f"got {getattr(self, name)}"
                )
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
        return (*super()._positive(), "desired_kl", "clipping_epsilon", "reward_scaling")

    def _fractions(self) -> tuple[str, ...]:
        return "discounting", "gae_lambda", "final_learning_rate", "normalizer_freeze_after"

    @property
    def steps_per_update(self) -> int:
        """Env steps of one training step (one batch of rollouts and its SGD epochs), per seed."""
        return self.batch_size * self.num_minibatches * self.unroll_length

    @property
    def updates_per_eval(self) -> int:
        """Training steps between two evaluations, as brax counts them."""
        return math.ceil(self.num_timesteps / (self.num_epochs * self.steps_per_update))

    @property
    def gradient_steps(self) -> int:
        """Minibatch gradient steps over the run."""
        return self.num_epochs * self.updates_per_eval * self.num_updates_per_batch * self.num_minibatches


@dataclasses.dataclass(frozen=True)
class SACConfig(TrainerConfig):
    """SAC: a replay prefill, then per update one step of every env and `grad_updates_per_step` gradient steps."""

    ALGO: ClassVar[str] = "sac"

    num_timesteps: int = _timesteps(1_500_000, ", the replay prefill included")
    num_envs: int = _num_envs(128)
    num_evals: int = _num_evals(
        16,
        " (on two host devices XLA holds memory per update until an epoch's program ends: fewer, longer epochs take "
        "more)",
    )
    learning_rate: float = _learning_rate(1e-3, " of the actor and the critic (the start of the schedule)")
    final_learning_rate: float = _final_learning_rate()
    learning_rate_warmup: float = _learning_rate_warmup()
    alpha_learning_rate: float = setting(3e-4, "Adam learning rate of the temperature")
    target_entropy: float = setting(
        -1.5, "policy entropy the temperature steers toward (nats; brax's -0.5 per action; lower: less noise)"
    )
    discounting: float = setting(0.98, "discount factor per control step")
    reward_scaling: float = setting(10.0, "factor on the reward seen by the learner")
    batch_size: int = setting(256, "transitions per gradient step")
    grad_updates_per_step: int = setting(8, "gradient steps per env step of the whole batch")
    tau: float = setting(0.005, "target-network Polyak rate")
    min_replay_size: int = setting(8192, "transitions collected before learning starts")
    max_replay_size: int = setting(1 << 20, "replay buffer capacity (never more than the run collects)")

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        super().validate(devices)
        check_warmup(self)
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
        return "discounting", "tau", "final_learning_rate"

    @property
    def gradient_steps(self) -> int:
        """Gradient steps of the actor (and of the critic) over the run, after the prefill."""
        return self.num_epochs * self.updates_per_eval * self.grad_updates_per_step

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

    ALGO: ClassVar[str] = "apg"

    num_timesteps: int = _timesteps(300_000)
    num_envs: int = _num_envs(64)
    learning_rate: float = _learning_rate(3e-3, " (the start of the schedule)")
    horizon_length: int = setting(32, "steps differentiated through per update")
    max_gradient_norm: float = setting(0.3, "global gradient-norm clip")
    use_schedule: bool = setting(True, "exponentially decaying learning rate")
    schedule_decay: float = setting(0.997, "learning-rate decay per update")
    adam_b1: float = setting(0.7, "Adam's first-moment decay (brax APG's 0.7)")
    adam_b2: float = setting(0.95, "Adam's second-moment decay (brax APG's 0.95)")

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
