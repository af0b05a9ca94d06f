"""One training run's configuration as a typed, frozen tree: the single source of its defaults and help texts.

`RunConfig` holds the trainer's hyperparameters (`PPOConfig`, `SACConfig` or `APGConfig`, under brax's names;
`quadsim_jax.agents.hyperparameters`), its networks (`PPONetworkConfig`, `SACNetworkConfig`, `APGNetworkConfig`),
the training env (an `EnvConfig` and `EnvParams` overrides) and the run's seeds (`RunSettings`).
`RunConfig.default(algo)` is what `python -m train <algo>` runs with no flags and `to_dict()` is that run's
`config.json`. Each field's help text is its metadata, from which the CLI's flags are generated. Every field's
type follows from its annotation: `from_dict` and `validate(devices)` check it (`quadsim_jax.agents.config_types`)
and raise ValueError naming the section and the field.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

from quadsim_jax.agents.config_types import (
    SEED_LIMIT,
    check_env_params,
    check_field_names,
    check_param_names,
    check_seeds,
    check_types,
    require_object,
    shown,
)
from quadsim_jax.agents.hyperparameters import (
    LR_SCHEDULES,
    APGConfig,
    PPOConfig,
    SACConfig,
    TrainerConfig,
    check_choices,
    help_text,
    setting,
)
from quadsim_jax.config import EnvConfig

ALGORITHMS = ("ppo", "sac", "apg")
ACTIVATIONS = ("swish", "silu", "relu", "elu", "tanh", "gelu")
DISTRIBUTIONS = ("tanh_normal", "normal")
BRAX_MIN_STD = 1e-3  # the floor of brax's tanh-normal std (`NormalTanhDistribution`)
__all__ = [
    "ACTIVATIONS",
    "ALGORITHMS",
    "DISTRIBUTIONS",
    "LR_SCHEDULES",
    "APGConfig",
    "APGNetworkConfig",
    "NetworkConfig",
    "PPOConfig",
    "PPONetworkConfig",
    "RunConfig",
    "RunSettings",
    "SACConfig",
    "SACNetworkConfig",
    "SEED_LIMIT",
    "TrainerConfig",
    "check_env_params",
    "check_seeds",
    "check_types",
    "help_text",
    "setting",
]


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
            sizes = getattr(self, name)
            if isinstance(sizes, Iterable) and not isinstance(sizes, (str, bytes, Mapping)):
                object.__setattr__(self, name, tuple(sizes))

    def validate(self) -> None:
        """Raises ValueError for an unknown activation or distribution, or a layer size below 1."""
        check_choices(self)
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
    policy_output_init_scale: float = setting(
        0.01, "factor on the policy's output-layer weights at initialisation (small: actions start near zero; brax: 1)"
    )
    policy_min_std: float = setting(
        0.5,
        f"floor of the tanh-normal policy's std before the squash (brax: {BRAX_MIN_STD:g}; the normal distribution's "
        "std has none)",
    )

    def validate(self) -> None:
        """Raises ValueError as `NetworkConfig.validate`, or for an initial std, output scale or std floor that is not
        positive and finite."""
        super().validate()
        for name in ("init_noise_std", "policy_output_init_scale", "policy_min_std"):
            value = getattr(self, name)
            if not 0 < value < float("inf"):
                raise ValueError(f"{name} must be positive and finite; got {value}")

    def _extra_kwargs(self) -> dict[str, Any]:
        kwargs: dict[str, Any] = {"distribution_type": self.distribution}
        if self.policy_output_init_scale != 1.0:
            kwargs["output_init_scale"] = self.policy_output_init_scale
        if self.distribution == "tanh_normal" and self.policy_min_std != BRAX_MIN_STD:
            kwargs["min_std"] = self.policy_min_std
        if self.distribution == "normal":  # a state-independent log-std parameter; the env clips to [-1, 1]
            kwargs.update(noise_std_type="log", init_noise_std=self.init_noise_std)
        return kwargs


@dataclasses.dataclass(frozen=True)
class SACNetworkConfig(NetworkConfig):
    """SAC's policy and critics."""

    LAYERS: ClassVar[tuple[str, ...]] = ("hidden_layer_sizes",)

    activation: str = setting(
        "swish",
        "hidden-layer activation (relu's flat pieces left some policies without torque near zero error)",
        choices=ACTIVATIONS,
    )
    hidden_layer_sizes: tuple[int, ...] = setting(
        (32, 32), "policy and Q MLP hidden sizes (per axis: laws of two errors and an action)"
    )
    per_axis_critic: bool = setting(
        True, "Q as a sum over the axes of one MLP of each axis' errors and action, as the cost is"
    )
    critic_layer_norm: bool = setting(True, "layer normalisation after each hidden layer of the critics")
    critic_activation: str = setting(
        "policy", "the critics' hidden-layer activation ('policy': the policy's)", choices=("policy", *ACTIVATIONS)
    )

    def _extra_kwargs(self) -> dict[str, Any]:
        kwargs = {"per_axis_critic": self.per_axis_critic, "q_network_layer_norm": self.critic_layer_norm}
        own = self.critic_activation != "policy"
        return {**kwargs, "critic_activation": self.critic_activation} if own else kwargs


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
        """Raises ValueError for no seed, a seed without a key of its own or a robust test of one episode."""
        if self.seeds < 1:
            raise ValueError(f"seeds must be at least 1; got {self.seeds}")
        if not 0 <= self.seed <= SEED_LIMIT - self.seeds:  # jax.random.PRNGKey(s) repeats keys beyond 32 bits
            raise ValueError(
                f"seed must be in [0, 2**32 - seeds] so that every seed has a key of its own; got {self.seed}"
            )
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
# The paper's reward is optimised by LQR, whose step response rises in 0.235 s on Table 3's test, past the 0.22 s
# of the paper's PPO row. The agents train on faster costs, whose LQRs rise in 0.152 s (APG: roll and pitch rates
# weighed 50 and their torques 1) and 0.187 s (PPO and SAC: roll and pitch torques weighed 4); scored on the
# paper's reward, they stay near LQR level.
TRAIN_COSTS: dict[str, dict[str, tuple[float, ...]]] = {
    "apg": {"q_coeffs": (200.0, 50.0, 200.0, 50.0, 200.0, 1.0), "r_coeffs": (1.0, 1.0, 10.0)},
    "ppo": {"r_coeffs": (4.0, 4.0, 10.0)},
    "sac": {"r_coeffs": (4.0, 4.0, 10.0)},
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
        if getattr(type(self.trainer), "ALGO", None) not in ALGORITHMS:
            raise ValueError(f"trainer must be a PPOConfig, SACConfig or APGConfig; got {type(self.trainer).__name__}")
        if type(self.network) is not NETWORKS[self.algo]:
            raise ValueError(
                f"network must be a {NETWORKS[self.algo].__name__} for {self.algo}; got {type(self.network).__name__}"
            )
        for name, kind, article in (("env", EnvConfig, "an"), ("run", RunSettings, "a")):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name} must be {article} {kind.__name__}; got {type(getattr(self, name)).__name__}")
        check_param_names(self.env_params)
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
        return cls(TRAINERS[algo](), NETWORKS[algo](), TRAIN_ENVS[algo], TRAIN_COSTS.get(algo, {}))

    def replace(self, **sections: Any) -> RunConfig:
        """A copy with fields of sections replaced: `replace(trainer={"num_envs": 64}, run={"seeds": 5})`; a
        section given as an object replaces it whole."""
        updates = {}
        for name, value in sections.items():
            if name not in SECTIONS:
                raise ValueError(f"sections must be among {', '.join(SECTIONS)}; got {name!r}")
            if name == "env_params":
                check_param_names(value)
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
        raises ValueError naming the field otherwise (`section.field` for a value of the wrong type)."""
        from quadsim_jax.env import make  # the env's own checks, across its fields

        for name in ("trainer", "network", "env", "run"):
            section = getattr(self, name)
            check_types(type(section), {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}, name)
        check_env_params(self.env_params)
        self.run.validate()
        self.network.validate()
        self.trainer.validate(self.trainer.devices_used(devices))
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
        """The tree `to_dict` wrote (any JSON value); raises ValueError naming a missing or unknown algorithm, a
        section that is not an object, or a field of an unknown name or of the wrong type."""
        keys = ", ".join(["algo", *SECTIONS])
        if not isinstance(data, Mapping):
            raise ValueError(f"a run config must be a JSON object of {keys}; got {shown(data)}")
        unknown = sorted(set(data) - {"algo", *SECTIONS}, key=str)
        if unknown:
            raise ValueError(f"a run config holds {keys}; got unknown keys {unknown}")
        if "algo" not in data:
            raise ValueError(f"algo is missing: a run config names its algorithm, one of {', '.join(ALGORITHMS)}")
        if not isinstance(data["algo"], str):
            raise ValueError(f"algo must be a string, one of {', '.join(ALGORITHMS)}; got {shown(data['algo'])}")
        default = cls.default(data["algo"])
        sections = {}
        for name in SECTIONS:
            if name in data and name != "env_params":
                require_object(name, data[name])
                sections[name] = check_types(type(getattr(default, name)), data[name], name)
        config = default.replace(**sections)
        return dataclasses.replace(config, env_params=check_env_params(data.get("env_params", {})))


def _replace_fields(section: Any, name: str, values: Mapping[str, Any]) -> Any:
    check_field_names(section, name, values)
    return dataclasses.replace(section, **values)
