"""One training run's configuration as a typed, frozen tree: the single source of its defaults and help texts.

`RunConfig` holds the trainer's hyperparameters (`PPOConfig`, `SACConfig` or `APGConfig`, under brax's names), its
networks (`PPONetworkConfig`, `SACNetworkConfig`, `APGNetworkConfig`), the training env (an `EnvConfig` and
`EnvParams` overrides) and the run's seeds (`RunSettings`). `RunConfig.default(algo)` is what `python -m train
<algo>` runs with no flags and `to_dict()` is that run's `config.json`. Each field's help text is its metadata,
from which the CLI's flags are generated; `validate(devices)` raises ValueError naming the bad field. A trainer's
schedule (`num_epochs` epochs of `updates_per_eval` updates of `steps_per_update` env steps, after
`initial_steps`) is what `quadsim_jax.agents.driver.train` runs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar

from quadsim_jax.config import PARAM_DEFAULTS, EnvConfig

ALGORITHMS = ("ppo", "sac", "apg")
LR_SCHEDULES = ("NONE", "ADAPTIVE_KL")
ACTIVATIONS = ("swish", "silu", "relu", "elu", "tanh", "gelu")
DISTRIBUTIONS = ("tanh_normal", "normal")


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


def _learning_rate(default: float, note: str = "") -> Any:
    return setting(default, f"Adam learning rate{note}")


def _check_choices(section: Any) -> None:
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
    num_evals: int = setting(6, "evaluations (progress lines) over the run, the first before training")
    num_eval_envs: int = setting(32, "episodes of the validation battery per evaluation during training")
    max_devices_per_host: int = setting(0, "use at most this many local devices (0: all)")
    deterministic_eval: bool = setting(True, "evaluate the policy's mean action")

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
        _check_choices(self)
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

    ALGO: ClassVar[str] = "ppo"

    num_timesteps: int = _timesteps(2_000_000)
    num_envs: int = _num_envs(256)
    learning_rate: float = _learning_rate(3e-3)
    discounting: float = setting(0.99, "discount factor per control step (50 Hz: 0.99 looks ~2 s ahead)")
    reward_scaling: float = setting(10.0, "factor on the reward seen by the learner")
    unroll_length: int = setting(10, "steps per env per rollout before an update")
    batch_size: int = setting(128, "sequences per minibatch")
    num_minibatches: int = setting(16, "minibatches per update epoch")
    num_updates_per_batch: int = setting(8, "epochs of SGD over each batch of rollouts")
    entropy_cost: float = setting(5e-3, "entropy bonus weight")
    clipping_epsilon: float = setting(0.3, "PPO ratio clipping")
    gae_lambda: float = setting(0.95, "GAE lambda")
    max_grad_norm: float = setting(1.0, "global gradient-norm clip (0: off)")
    learning_rate_schedule: str = setting(
        "NONE", "ADAPTIVE_KL: brax adapts the lr toward desired_kl", choices=LR_SCHEDULES
    )
    desired_kl: float = setting(0.01, "target KL per minibatch for the ADAPTIVE_KL schedule")
    learning_rate_schedule_min_lr: float = setting(1e-5, "lower lr bound of ADAPTIVE_KL")
    learning_rate_schedule_max_lr: float = setting(1e-2, "upper lr bound of ADAPTIVE_KL")

    def validate(self, devices: int) -> None:
        """Raises ValueError if the settings cannot run on `devices` devices."""
        super().validate(devices)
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

    ALGO: ClassVar[str] = "sac"

    num_timesteps: int = _timesteps(500_000, ", the replay prefill included")
    num_envs: int = _num_envs(128)
    learning_rate: float = _learning_rate(1e-3, " of the actor and the critic")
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


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The policy's activation and structure (`quadsim_jax.agents.networks`), shared by every trainer."""

    LAYERS: ClassVar[tuple[str, ...]] = ()  # the fields that are hidden-layer sizes

    activation: str = setting("swish", "hidden-layer activation", choices=ACTIVATIONS)
    odd_policy: bool = setting(True, "policy(-obs) = -policy(obs): no torque at zero error, so no steady-state offset")
    per_axis_policy: bool = setting(
        True, "each axis' action from its own angle and rate errors (one MLP shared by the axes)"
    )
    anchored_policy: bool = setting(
        False, "subtract the policy's mean at zero error (no offset, cheaper than odd_policy)"
    )

    def __post_init__(self):
        for name in self.LAYERS:  # a list (from JSON or a flag) becomes the tuple the factory takes
            object.__setattr__(self, name, tuple(getattr(self, name)))

    def validate(self) -> None:
        """Raises ValueError for an unknown activation or distribution, or a layer size below 1."""
        _check_choices(self)
        for name in self.LAYERS:
            sizes = getattr(self, name)
            if not sizes or any(not isinstance(n, int) or isinstance(n, bool) or n < 1 for n in sizes):
                raise ValueError(f"{name} must be one or more positive layer sizes; got {list(sizes)}")

    def factory_kwargs(self) -> dict[str, Any]:
        """The network factory's keyword arguments (`quadsim_jax.agents.networks`), the activation by name."""
        kwargs: dict[str, Any] = {name: getattr(self, name) for name in self.LAYERS}
        kwargs.update(odd_policy=self.odd_policy, per_axis_policy=self.per_axis_policy)
        kwargs.update(anchored_policy=self.anchored_policy)
        return {**kwargs, **self._extra_kwargs(), "activation": self.activation}

    def _extra_kwargs(self) -> dict[str, Any]:
        return {}


@dataclasses.dataclass(frozen=True)
class PPONetworkConfig(NetworkConfig):
    """PPO's policy and value networks."""

    LAYERS: ClassVar[tuple[str, ...]] = ("policy_hidden_layer_sizes", "value_hidden_layer_sizes")

    policy_hidden_layer_sizes: tuple[int, ...] = setting(
        (32,), "policy MLP hidden sizes (per axis: a law of two errors)"
    )
    value_hidden_layer_sizes: tuple[int, ...] = setting((64, 64), "value MLP hidden sizes")
    distribution: str = setting("tanh_normal", "policy action distribution", choices=DISTRIBUTIONS)
    init_noise_std: float = setting(0.3, "initial std of the policy's Gaussian (distribution normal only)")

    def _extra_kwargs(self) -> dict[str, Any]:
        kwargs: dict[str, Any] = {"distribution_type": self.distribution}
        if self.distribution == "normal":  # a state-independent log-std parameter; the env clips to [-1, 1]
            kwargs.update(noise_std_type="log", init_noise_std=self.init_noise_std)
        return kwargs


@dataclasses.dataclass(frozen=True)
class SACNetworkConfig(NetworkConfig):
    """SAC's policy and critics."""

    LAYERS: ClassVar[tuple[str, ...]] = ("hidden_layer_sizes",)

    activation: str = setting("relu", "hidden-layer activation", choices=ACTIVATIONS)
    hidden_layer_sizes: tuple[int, ...] = setting(
        (32, 32), "policy and Q MLP hidden sizes (per axis: laws of two errors and an action)"
    )
    per_axis_critic: bool = setting(
        True, "Q as a sum over the axes of one MLP of each axis' errors and action, as the cost is"
    )

    def _extra_kwargs(self) -> dict[str, Any]:
        return {"per_axis_critic": self.per_axis_critic}


@dataclasses.dataclass(frozen=True)
class APGNetworkConfig(NetworkConfig):
    """APG's policy."""

    LAYERS: ClassVar[tuple[str, ...]] = ("hidden_layer_sizes",)

    activation: str = setting("elu", "hidden-layer activation", choices=ACTIVATIONS)
    hidden_layer_sizes: tuple[int, ...] = setting((32, 32), "policy MLP hidden sizes (per axis: a law of two errors)")


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Which seeds train, and the evaluation after training."""

    seed: int = setting(0, "first seed")
    seeds: int = setting(1, "independent seeds (seed, seed + 1, ...); mean and 95% CI")
    eval_episodes: int = setting(0, "also run the robust test with this many episodes (0: off)")

    def validate(self) -> None:
        """Raises ValueError for fewer than one seed or a robust test of one episode."""
        if self.seeds < 1:
            raise ValueError(f"seeds must be at least 1; got {self.seeds}")
        if self.eval_episodes < 0 or self.eval_episodes == 1:
            raise ValueError(f"eval_episodes must be 0 (off) or at least 2; got {self.eval_episodes}")

    @property
    def seed_list(self) -> list[int]:
        """`seed, seed + 1, ...`: `seeds` of them."""
        return [self.seed + i for i in range(self.seeds)]


TRAINERS: dict[str, type[TrainerConfig]] = {"ppo": PPOConfig, "sac": SACConfig, "apg": APGConfig}
NETWORKS: dict[str, type[NetworkConfig]] = {"ppo": PPONetworkConfig, "sac": SACNetworkConfig, "apg": APGNetworkConfig}

# Termination carries no penalty and every reward is negative, so a soft-limit termination would teach the agent
# to spin up and end its episodes early: training envs run their full time instead. PPO and SAC train on the
# paper's 5 s episodes, the length of its test and of the validation battery (which takes the training env's
# t_end); APG trains on 2 s episodes, and its validation battery runs 2 s episodes too.
TRAIN_ENVS: dict[str, EnvConfig] = {
    algo: EnvConfig(random_initial_attitude=True, terminate_on_soft_limit=False, t_end=t_end)
    for algo, t_end in (("ppo", 5.0), ("sac", 5.0), ("apg", 2.0))
}
SECTIONS = ("trainer", "network", "env", "env_params", "run")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything one training run is: `python -m train <algo>`'s flags, `config.json` and a checkpoint's
    `run_config.json` are this tree."""

    trainer: PPOConfig | SACConfig | APGConfig
    network: PPONetworkConfig | SACNetworkConfig | APGNetworkConfig
    env: EnvConfig
    env_params: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # EnvParams overrides
    run: RunSettings = RunSettings()

    def __post_init__(self):
        if self.trainer.ALGO not in ALGORITHMS:
            raise ValueError(f"trainer must be a PPOConfig, SACConfig or APGConfig; got {type(self.trainer).__name__}")
        if type(self.network) is not NETWORKS[self.algo]:
            raise ValueError(
                f"network must be a {NETWORKS[self.algo].__name__} for {self.algo}; got {type(self.network).__name__}"
            )
        unknown = sorted(set(self.env_params) - set(PARAM_DEFAULTS))
        if unknown:
            raise ValueError(f"env_params must name EnvParams fields ({', '.join(PARAM_DEFAULTS)}); got {unknown}")
        params = {k: tuple(v) if isinstance(v, (list, tuple)) else v for k, v in self.env_params.items()}
        object.__setattr__(self, "env_params", params)

    @property
    def algo(self) -> str:
        """'ppo', 'sac' or 'apg'."""
        return self.trainer.ALGO

    @classmethod
    def default(cls, algo: str) -> RunConfig:
        """What `python -m train <algo>` runs with no flags."""
        if algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)}; got {algo!r}")
        return cls(trainer=TRAINERS[algo](), network=NETWORKS[algo](), env=TRAIN_ENVS[algo])

    def replace(self, **sections: Any) -> RunConfig:
        """A copy with fields of sections replaced: `replace(trainer={"num_envs": 64}, run={"seeds": 5})`; a
        section given as an object replaces it whole."""
        updates = {}
        for name, value in sections.items():
            if name not in SECTIONS:
                raise ValueError(f"sections must be among {', '.join(SECTIONS)}; got {name!r}")
            if name == "env_params":
                updates[name] = {**self.env_params, **value}
            elif isinstance(value, Mapping):
                updates[name] = _replace_fields(getattr(self, name), name, value)
            else:
                updates[name] = value
        return dataclasses.replace(self, **updates)

    def env_settings(self) -> dict[str, Any]:
        """The training env's keyword arguments of `quadsim_jax.make`."""
        return {**dataclasses.asdict(self.env), **self.env_params}

    def validate(self, devices: int = 1) -> RunConfig:
        """Itself, if it can run on `devices` devices (a run uses at most `trainer.max_devices_per_host`);
        raises ValueError (TypeError for a wrongly typed env value) naming the field otherwise."""
        from quadsim_jax.env import make  # the env's own checks, across its fields

        if self.trainer.max_devices_per_host:
            devices = min(devices, self.trainer.max_devices_per_host)
        self.run.validate()
        self.network.validate()
        self.trainer.validate(devices)
        make(**self.env_settings())
        return self

    def to_dict(self) -> dict[str, Any]:
        """The tree as JSON-able values: `{"algo", "trainer", "network", "env", "env_params", "run"}`."""
        out: dict[str, Any] = {"algo": self.algo}
        for name in SECTIONS:
            section = getattr(self, name)
            values = dict(section) if name == "env_params" else dataclasses.asdict(section)
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunConfig:
        """The tree `to_dict` wrote; raises ValueError naming an unknown algorithm, section or field."""
        unknown = sorted(set(data) - {"algo", *SECTIONS})
        if unknown:
            raise ValueError(f"a run config holds {', '.join(['algo', *SECTIONS])}; got unknown keys {unknown}")
        sections = {name: data[name] for name in SECTIONS if name in data and name != "env_params"}
        config = cls.default(data.get("algo", "")).replace(**sections)
        return dataclasses.replace(config, env_params=data.get("env_params", {}))


def _replace_fields(section: Any, name: str, values: Mapping[str, Any]) -> Any:
    known = {f.name for f in dataclasses.fields(section)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{name} has no field(s) {unknown}; its fields: {', '.join(sorted(known))}")
    return dataclasses.replace(section, **values)
