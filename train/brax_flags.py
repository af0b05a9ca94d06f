"""The flags of `python -m train {ppo,sac,apg}`: hyperparameters, network shape, run and env settings."""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any

import jax

from quadsim_jax.agents.configs import LR_SCHEDULES, APGConfig, PPOConfig, SACConfig
from quadsim_jax.config import INTEGRATORS, PARAM_DEFAULTS, REFERENCE_MODES, RESET_MODES, EnvConfig
from quadsim_jax.env import make
from train import distributed
from train.cli import HelpFormatter, Parser, UsageError, versions

ALGORITHMS = ("ppo", "sac", "apg")
ACTIVATIONS = ("swish", "silu", "relu", "elu", "tanh", "gelu")
DISTRIBUTIONS = ("tanh_normal", "normal")

# Termination carries no penalty and every reward is negative, so a soft-limit termination would teach the
# agent to spin up and end its episodes early: training envs run their full time instead. PPO and SAC train on
# the paper's 5 s episodes, the length of its test and of the validation battery (which takes the training
# env's t_end); APG trains on 2 s episodes, and its validation battery runs 2 s episodes too.
TRAIN_ENV: dict[str, dict[str, Any]] = {
    "ppo": {"random_initial_attitude": True, "terminate_on_soft_limit": False, "t_end": 5.0},
    "sac": {"random_initial_attitude": True, "terminate_on_soft_limit": False, "t_end": 5.0},
    "apg": {"random_initial_attitude": True, "terminate_on_soft_limit": False, "t_end": 2.0},
}

PPO_HELP = {
    "num_timesteps": "env steps to train for (per seed)",
    "num_envs": "parallel training envs per seed (split across local devices)",
    "learning_rate": "Adam learning rate",
    "discounting": "discount factor per control step (50 Hz: 0.99 looks ~2 s ahead)",
    "reward_scaling": "factor on the reward seen by the learner",
    "normalize_observations": "running mean/std observation normaliser (saved with the policy)",
    "num_evals": "evaluations (progress lines) over the run, the first before training",
    "num_eval_envs": "episodes of the validation battery per evaluation during training",
    "unroll_length": "steps per env per rollout before an update",
    "batch_size": "sequences per minibatch",
    "num_minibatches": "minibatches per update epoch",
    "num_updates_per_batch": "epochs of SGD over each batch of rollouts",
    "entropy_cost": "entropy bonus weight",
    "clipping_epsilon": "PPO ratio clipping",
    "gae_lambda": "GAE lambda",
    "max_grad_norm": "global gradient-norm clip (0: off)",
    "learning_rate_schedule": f"one of {', '.join(LR_SCHEDULES)} (ADAPTIVE_KL: brax adapts the lr toward desired_kl)",
    "desired_kl": "target KL per minibatch for the ADAPTIVE_KL schedule",
    "learning_rate_schedule_min_lr": "lower lr bound of ADAPTIVE_KL",
    "learning_rate_schedule_max_lr": "upper lr bound of ADAPTIVE_KL",
    "max_devices_per_host": "use at most this many local devices (0: all)",
    "deterministic_eval": "evaluate the policy's mean action",
}
PPO_NETWORK: dict[str, tuple[Any, str]] = {
    "activation": ("swish", f"hidden-layer activation, one of {', '.join(ACTIVATIONS)}"),
    "policy_hidden_layer_sizes": ((32,), "policy MLP hidden sizes (per axis: a law of two errors)"),
    "value_hidden_layer_sizes": ((64, 64), "value MLP hidden sizes"),
    "distribution": ("tanh_normal", f"policy action distribution, one of {', '.join(DISTRIBUTIONS)}"),
    "odd_policy": (True, "policy(-obs) = -policy(obs): no torque at zero error, so no steady-state offset"),
    "per_axis_policy": (True, "each axis' action from its own angle and rate errors (one MLP shared by the axes)"),
    "anchored_policy": (False, "subtract the policy's mean at zero error (no offset, cheaper than odd_policy)"),
    "init_noise_std": (0.3, "initial std of the policy's Gaussian (distribution normal only)"),
}
STRUCTURE_FLAGS = ("odd_policy", "per_axis_policy", "anchored_policy")  # every trainer's policy takes them
POLICY_STRUCTURE = {name: PPO_NETWORK[name] for name in STRUCTURE_FLAGS}
SAC_HELP = {
    "num_timesteps": "env steps to train for (per seed, the replay prefill included)",
    "num_envs": "parallel training envs per seed (split across local devices)",
    "learning_rate": "Adam learning rate of the actor and the critic",
    "alpha_learning_rate": "Adam learning rate of the temperature",
    "target_entropy": "policy entropy the temperature steers toward (nats; lower: less exploration noise)",
    "discounting": "discount factor per control step",
    "reward_scaling": "factor on the reward seen by the learner",
    "batch_size": "transitions per gradient step",
    "grad_updates_per_step": "gradient steps per env step of the whole batch",
    "tau": "target-network Polyak rate",
    "min_replay_size": "transitions collected before learning starts",
    "max_replay_size": "replay buffer capacity (never more than the run collects)",
    "normalize_observations": "running mean/std observation normaliser (saved with the policy)",
    "num_evals": "evaluations (progress lines) over the run, the first before training",
    "num_eval_envs": "episodes of the validation battery per evaluation during training",
    "max_devices_per_host": "use at most this many local devices (0: all)",
    "deterministic_eval": "evaluate the policy's mean action",
}
SAC_NETWORK: dict[str, tuple[Any, str]] = {
    "activation": ("relu", f"hidden-layer activation, one of {', '.join(ACTIVATIONS)}"),
    "hidden_layer_sizes": ((32, 32), "policy and Q MLP hidden sizes (per axis: laws of two errors and an action)"),
    **POLICY_STRUCTURE,
    "per_axis_critic": (True, "Q as a sum over the axes of one MLP of each axis' errors and action, as the cost is"),
}
APG_HELP = {
    "num_timesteps": "env steps to train for (per seed)",
    "num_envs": "parallel training envs per seed (split across local devices)",
    "learning_rate": "Adam learning rate (the start of the schedule)",
    "horizon_length": "steps differentiated through per update",
    "max_gradient_norm": "global gradient-norm clip",
    "use_schedule": "exponentially decaying learning rate",
    "schedule_decay": "learning-rate decay per update",
    "adam_b1": "Adam's first-moment decay (brax APG's 0.7)",
    "adam_b2": "Adam's second-moment decay (brax APG's 0.95)",
    "normalize_observations": "running mean/std observation normaliser (saved with the policy)",
    "num_evals": "evaluations (progress lines) over the run, the first before training",
    "num_eval_envs": "episodes of the validation battery per evaluation during training",
    "max_devices_per_host": "use at most this many local devices (0: all)",
    "deterministic_eval": "evaluate the policy's mean action",
}
APG_NETWORK: dict[str, tuple[Any, str]] = {
    "activation": ("elu", f"hidden-layer activation, one of {', '.join(ACTIVATIONS)}"),
    "hidden_layer_sizes": ((32, 32), "policy MLP hidden sizes (per axis: a law of two errors)"),
    **POLICY_STRUCTURE,
}
NETWORK_FLAGS = {
    "ppo": ("policy_hidden_layer_sizes", "value_hidden_layer_sizes"),
    "sac": ("hidden_layer_sizes",),
    "apg": ("hidden_layer_sizes",),
}
ENV_CHOICES = {"integrator": INTEGRATORS, "reset_mode": RESET_MODES, "reference_mode": REFERENCE_MODES}


def hyperparameter_flags(algo: str) -> dict[str, tuple[Any, str]]:
    """`{name: (default, help)}` of `algo`'s hyperparameters and network settings."""
    if algo == "ppo":
        return {**{f.name: (f.default, PPO_HELP[f.name]) for f in dataclasses.fields(PPOConfig)}, **PPO_NETWORK}
    if algo == "apg":
        return {**{f.name: (f.default, APG_HELP[f.name]) for f in dataclasses.fields(APGConfig)}, **APG_NETWORK}
    return {**{f.name: (f.default, SAC_HELP[f.name]) for f in dataclasses.fields(SACConfig)}, **SAC_NETWORK}


def default_compilation_cache() -> str:
    """`$JAX_COMPILATION_CACHE_DIR` if set, else `$XDG_CACHE_HOME/quadsim_jax/jax` (`~/.cache/...`)."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "quadsim_jax", "jax")


def add_compilation_cache_flag(group) -> None:
    """`--compilation-cache DIR` (default `default_compilation_cache()`; '' turns it off)."""
    group.add_argument(
        "--compilation-cache",
        default=default_compilation_cache(),
        help="folder of JAX's persistent compilation cache ('' turns it off): a rerun skips most compilation",
    )


def use_compilation_cache(folder: str) -> None:
    """Turns JAX's persistent compilation cache on in `folder` (nothing for '')."""
    if folder:
        jax.config.update("jax_compilation_cache_dir", folder)


def build_parser(algo: str) -> argparse.ArgumentParser:
    """The argument parser of `python -m train <algo>`; every hyperparameter and env setting is a flag."""
    parser = Parser(
        prog=f"python -m train {algo}",
        description=f"Train {algo.upper()} on QuadSim, then run the paper's test on its four variants.",
        formatter_class=HelpFormatter,
    )
    group = parser.add_argument_group("run")
    group.add_argument("--seed", type=int, default=0, help="first seed")
    group.add_argument("--seeds", type=int, default=1, help="independent seeds (seed, seed + 1, ...); mean and 95%% CI")
    group.add_argument("--out", default=None, help="results folder (default: runs/<algo>-<timestamp>)")
    group.add_argument("--resume", default=None, help="checkpoint folder to start every seed from")
    group.add_argument("--eval-episodes", type=int, default=0, help="also run the robust test with this many episodes")
    add_compilation_cache_flag(group)
    distributed.add_flags(parser)
    hyper = parser.add_argument_group(f"{algo} hyperparameters")
    for name, (default, help_text) in hyperparameter_flags(algo).items():
        _add_flag(hyper, name, default, help_text)
    env = parser.add_argument_group("training environment (EnvConfig and EnvParams fields)")
    for field in dataclasses.fields(EnvConfig):
        default = TRAIN_ENV[algo].get(field.name, field.default)
        choices = ENV_CHOICES.get(field.name)
        help_text = f"EnvConfig.{field.name}" + (f", one of {', '.join(choices)}" if choices else "")
        _add_flag(env, field.name, default, help_text)
    for name, default in PARAM_DEFAULTS.items():
        text = f"EnvParams.{name} (default: {default})"
        _add_flag(env, name, None, text, float_list=isinstance(default, tuple))
    return parser


def _add_flag(group, name: str, default: Any, help_text: str, float_list: bool = False) -> None:
    flag = "--" + name.replace("_", "-")
    if isinstance(default, bool):
        group.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_text)
    elif isinstance(default, tuple):
        group.add_argument(flag, type=int, nargs="+", default=list(default), metavar="N", help=help_text)
    elif float_list:
        group.add_argument(flag, type=float, nargs="+", default=None, metavar="X", help=help_text)
    elif default is None:
        group.add_argument(flag, type=float, default=None, help=help_text)
    else:
        group.add_argument(flag, type=type(default), default=default, help=help_text)


def resolve(algo: str, args: argparse.Namespace, devices: int) -> dict[str, Any]:
    """The run's full configuration as plain JSON-able values; raises UsageError on bad settings."""
    values = vars(args)
    hyper = {name: values[name] for name in hyperparameter_flags(algo)}
    for name in NETWORK_FLAGS[algo]:
        hyper[name] = [int(n) for n in hyper[name]]
        if any(n <= 0 for n in hyper[name]):
            raise UsageError(f"--{name.replace('_', '-')} must be positive layer sizes; got {hyper[name]}")
    if hyper["activation"] not in ACTIVATIONS:
        raise UsageError(f"--activation must be one of {', '.join(ACTIVATIONS)}; got {hyper['activation']!r}")
    if algo == "ppo" and hyper["distribution"] not in DISTRIBUTIONS:
        raise UsageError(f"--distribution must be one of {', '.join(DISTRIBUTIONS)}; got {hyper['distribution']!r}")
    for name in ("num_timesteps", "num_envs", "num_evals", "num_eval_envs"):
        if hyper[name] < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be at least 1; got {hyper[name]}")
    if values["seeds"] < 1:
        raise UsageError(f"--seeds must be at least 1; got {values['seeds']}")
    if values["eval_episodes"] < 0 or values["eval_episodes"] == 1:
        raise UsageError(f"--eval-episodes must be 0 (off) or at least 2; got {values['eval_episodes']}")
    if hyper["max_devices_per_host"]:
        devices = min(devices, hyper["max_devices_per_host"])
    env_fields = [f.name for f in dataclasses.fields(EnvConfig)] + list(PARAM_DEFAULTS)
    env_kwargs = {name: values[name] for name in env_fields if values[name] is not None}
    env_kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in env_kwargs.items()}
    try:
        make(**env_kwargs)
        trainer_config(algo, hyper).validate(devices)
    except (TypeError, ValueError) as error:
        raise UsageError(str(error)) from None
    return {
        "algo": algo,
        "hyperparameters": hyper,
        "env": env_kwargs,
        "seed": values["seed"],
        "seeds": values["seeds"],
        "resume": values["resume"],
        "eval_episodes": values["eval_episodes"],
        "compilation_cache": values["compilation_cache"],
        "devices": devices,
        "versions": versions(),
    }


TRAINER_CONFIGS = {"ppo": PPOConfig, "sac": SACConfig, "apg": APGConfig}


def trainer_config(algo: str, hyper: dict[str, Any]) -> PPOConfig | SACConfig | APGConfig:
    """The `PPOConfig`, `SACConfig` or `APGConfig` of resolved hyperparameters."""
    cls = TRAINER_CONFIGS[algo]
    return cls(**{f.name: hyper[f.name] for f in dataclasses.fields(cls)})


def network_kwargs(algo: str, hyper: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments of the network factory for `algo`, the activation as its name."""
    kwargs: dict[str, Any] = {name: tuple(hyper[name]) for name in NETWORK_FLAGS[algo]}
    kwargs.update({name: hyper[name] for name in STRUCTURE_FLAGS})
    if algo == "sac":
        kwargs.update(per_axis_critic=hyper["per_axis_critic"])
    if algo == "ppo":
        kwargs.update(distribution_type=hyper["distribution"])
        if hyper["distribution"] == "normal":  # a state-independent log-std parameter; the env clips to [-1, 1]
            kwargs.update(noise_std_type="log", init_noise_std=hyper["init_noise_std"])
    return {**kwargs, "activation": hyper["activation"]}
