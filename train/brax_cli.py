"""Brax PPO, SAC and APG on the vectorised QuadSim env, then the paper's evaluation (`python -m train ppo`)."""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import pathlib
import sys
import time
from typing import Any

import jax
import numpy as np

from quadsim_jax import checkpoint, evaluation
from quadsim_jax.brax_env import BraxQuadSimEnv, quiet_import, wrap_for_training
from quadsim_jax.config import PARAM_DEFAULTS, EnvConfig
from quadsim_jax.env import make, make_paper_eval
from train import ppo_seeds

ALGORITHMS = ("ppo", "sac", "apg")
ACTIVATIONS = ("swish", "silu", "relu", "elu", "tanh", "gelu")
DISTRIBUTIONS = ("tanh_normal", "normal")
LR_SCHEDULES = ("NONE", "ADAPTIVE_KL")  # brax's ppo_optimizer.LRSchedule

# Termination carries no penalty and every reward is negative, so a soft-limit termination would teach the
# agent to spin up and end its episodes early: training envs run their full time instead.
# Two-second training episodes spend more of the budget on transients than on holding the reference.
TRAIN_ENV_DEFAULTS: dict[str, Any] = {"random_initial_attitude": True, "terminate_on_soft_limit": False, "t_end": 2.0}
# PPO: five-second episodes, as in the paper's test; two-second ones left it a ~0.1 rad steady-state error.
TRAIN_ENV_OVERRIDES: dict[str, dict[str, Any]] = {"ppo": {"t_end": 5.0}, "sac": {}, "apg": {}}

COMMON: dict[str, tuple[Any, str]] = {
    "num_timesteps": (2_000_000, "env steps to train for (per seed)"),
    "num_envs": (256, "parallel training envs (split across local devices)"),
    "learning_rate": (1e-3, "Adam learning rate"),
    "discounting": (0.98, "discount factor per control step (50 Hz: 0.98 looks ~1 s ahead, 0.99 ~2 s)"),
    "reward_scaling": (1.0, "factor on the reward seen by the learner"),
    "normalize_observations": (True, "running mean/std observation normaliser (saved with the policy)"),
    "num_evals": (6, "evaluations (progress lines) over the run, the first before training"),
    "num_eval_envs": (1, "episodes per evaluation of the paper's test during training"),
    "activation": ("swish", f"hidden-layer activation, one of {ACTIVATIONS}"),
    "max_devices_per_host": (0, "use at most this many local devices (0: all)"),
}

ALGO_FLAGS: dict[str, dict[str, tuple[Any, str]]] = {
    "ppo": {
        "unroll_length": (10, "steps per env per rollout before an update"),
        "batch_size": (256, "sequences per minibatch"),
        "num_minibatches": (16, "minibatches per update epoch"),
        "num_updates_per_batch": (8, "epochs of SGD over each batch of rollouts"),
        "entropy_cost": (0.0, "entropy bonus weight"),
        "clipping_epsilon": (0.3, "PPO ratio clipping"),
        "gae_lambda": (0.95, "GAE lambda"),
        "max_grad_norm": (1.0, "global gradient-norm clip (0: off); keeps lr 3e-3 stable"),
        "learning_rate_schedule": ("NONE", "NONE, or ADAPTIVE_KL: brax adapts the lr toward desired_kl "
                                   "(with these defaults it stalled learning at -8)"),
        "desired_kl": (0.01, "target KL per update for the ADAPTIVE_KL schedule"),
        "policy_hidden_layer_sizes": ((32,), "policy MLP hidden sizes (per axis: a law of two errors)"),
        "value_hidden_layer_sizes": ((64, 64), "value MLP hidden sizes"),
        "distribution": ("tanh_normal", f"policy action distribution, one of {DISTRIBUTIONS}"),
        "odd_policy": (True, "policy(-obs) = -policy(obs): no torque at zero error, so no steady-state offset"),
        "per_axis_policy": (True, "each axis' action from its own angle and rate errors (one MLP shared by the axes)"),
        "anchored_policy": (False, "subtract the policy's mean at zero error (no offset, cheaper than odd_policy)"),
        "init_noise_std": (0.3, "initial std of the policy's Gaussian (normal only: tanh_normal learns a "
                           "state-dependent std from the MLP, softplus(0) ~ 0.69 at init)"),
    },
    "sac": {
        "batch_size": (256, "transitions per gradient step"),
        "grad_updates_per_step": (8, "gradient steps per env step of the whole batch"),
        "tau": (0.005, "target-network Polyak rate"),
        "min_replay_size": (8192, "transitions collected before learning starts"),
        "max_replay_size": (1 << 20, "replay buffer capacity"),
        "hidden_layer_sizes": ((64, 64), "policy and Q MLP hidden sizes"),
    },
    "apg": {
        "horizon_length": (32, "steps differentiated through per update"),
        "max_gradient_norm": (1.0, "global gradient-norm clip"),
        "use_schedule": (True, "exponentially decaying learning rate"),
        "schedule_decay": (0.997, "learning-rate decay per update"),
        "hidden_layer_sizes": ((32, 32), "policy MLP hidden sizes"),
    },
}

ALGO_OVERRIDES: dict[str, dict[str, Any]] = {
    # PPO: lr 3e-3 with a gradient clip of 1 learnt fastest and most reliably of the settings tried (issue 3);
    # discount 0.99 looks ~2 s ahead, past a ~1 s settling (0.98 left a steady-state error, 0.995 did not learn).
    # Reward scaling 10 (the normalised cost is ~1e-3 per step) with the odd per-axis policy met the quality goals.
    # The policy's one hidden layer of 32: training time goes with its width (the odd per-axis policy runs six
    # rows per observation); (64, 64) took 120-155 s for 2 M steps, (64,) 75 s, (32,) 56 s, with similar results.
    "ppo": {"learning_rate": 3e-3, "discounting": 0.99, "reward_scaling": 10.0},
    "sac": {"num_timesteps": 500_000, "num_envs": 128, "learning_rate": 1e-3, "activation": "relu"},
    "apg": {"num_timesteps": 1_000_000, "num_envs": 64, "learning_rate": 1e-3, "activation": "elu"},
}

NETWORK_FLAGS = {
    "ppo": ("policy_hidden_layer_sizes", "value_hidden_layer_sizes"),
    "sac": ("hidden_layer_sizes",),
    "apg": ("hidden_layer_sizes",),
}


def default_compilation_cache() -> str:
    """`$JAX_COMPILATION_CACHE_DIR` if set, else `$XDG_CACHE_HOME/quadsim_jax/jax` (`~/.cache/...`)."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "quadsim_jax", "jax")


def defaults(algo: str) -> dict[str, Any]:
    """Resolved default hyperparameters of `algo`."""
    values = {name: default for name, (default, _) in {**COMMON, **ALGO_FLAGS[algo]}.items()}
    return {**values, **ALGO_OVERRIDES[algo]}


def build_parser(algo: str) -> argparse.ArgumentParser:
    """The argument parser of `python -m train <algo>`; every hyperparameter and env setting is a flag."""
    parser = argparse.ArgumentParser(
        prog=f"python -m train {algo}",
        description=f"Train {algo.upper()} (brax) on QuadSim, then run the paper's test on its four variants.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    run = parser.add_argument_group("run")
    run.add_argument("--seed", type=int, default=0, help="first seed")
    run.add_argument("--seeds", type=int, default=1, help="independent seeds (seed, seed + 1, ...); mean and 95%% CI")
    run.add_argument("--out", default=None, help="results folder (default runs/<algo>-<timestamp>)")
    run.add_argument("--resume", default=None, help="checkpoint folder to start from (ppo, sac)")
    run.add_argument("--eval-episodes", type=int, default=0, help="also run the robust test with this many episodes")
    run.add_argument(
        "--compilation-cache",
        default=default_compilation_cache(),
        help="folder of JAX's persistent compilation cache ('' turns it off): a rerun skips most compilation",
    )
    values = defaults(algo)
    hyper = parser.add_argument_group(f"{algo} hyperparameters")
    for name, (_, help_text) in {**COMMON, **ALGO_FLAGS[algo]}.items():
        _add_flag(hyper, name, values[name], help_text)
    env = parser.add_argument_group("training environment (EnvConfig and EnvParams fields)")
    for field in dataclasses.fields(EnvConfig):
        env_defaults = {**TRAIN_ENV_DEFAULTS, **TRAIN_ENV_OVERRIDES[algo]}
        _add_flag(env, field.name, env_defaults.get(field.name, field.default), f"EnvConfig.{field.name}")
    for name, default in PARAM_DEFAULTS.items():
        _add_flag(env, name, None, f"EnvParams.{name} (default {default})", float_list=isinstance(default, tuple))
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


def resolve(algo: str, args: argparse.Namespace) -> dict[str, Any]:
    """The run's full configuration as plain JSON-able values; raises ValueError on bad settings."""
    values = vars(args)
    hyper = {name: values[name] for name in {**COMMON, **ALGO_FLAGS[algo]}}
    for name in NETWORK_FLAGS[algo]:
        hyper[name] = [int(n) for n in hyper[name]]
        if any(n <= 0 for n in hyper[name]):
            raise ValueError(f"{name} must be positive layer sizes; got {hyper[name]}")
    if algo == "ppo" and hyper["distribution"] not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {DISTRIBUTIONS}; got {hyper['distribution']!r}")
    if algo == "ppo" and hyper["learning_rate_schedule"] not in LR_SCHEDULES:
        raise ValueError(f"learning_rate_schedule must be one of {LR_SCHEDULES}; got {hyper['learning_rate_schedule']!r}")
    if algo == "ppo" and hyper["desired_kl"] <= 0:
        raise ValueError(f"desired_kl must be positive; got {hyper['desired_kl']}")
    if hyper["activation"] not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {ACTIVATIONS}; got {hyper['activation']!r}")
    for name in ("num_timesteps", "num_envs", "num_evals", "num_eval_envs"):
        if hyper[name] < 1:
            raise ValueError(f"{name} must be at least 1; got {hyper[name]}")
    if values["seeds"] < 1:
        raise ValueError(f"seeds must be at least 1; got {values['seeds']}")
    if values["resume"] is not None and values["seeds"] > 1:
        raise ValueError(f"resume starts one seed from one checkpoint: seeds must be 1; got {values['seeds']}")
    if values["resume"] is not None and algo == "apg":
        raise ValueError("resume must be unset for apg (brax's APG trainer cannot restore); use ppo or sac")
    env_fields = [f.name for f in dataclasses.fields(EnvConfig)] + list(PARAM_DEFAULTS)
    env_kwargs = {name: values[name] for name in env_fields if values[name] is not None}
    env_kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in env_kwargs.items()}
    make(**env_kwargs)
    devices = jax.local_device_count()
    if hyper["max_devices_per_host"]:
        devices = min(devices, hyper["max_devices_per_host"])
    if hyper["num_envs"] % devices:
        raise ValueError(f"num_envs must be a multiple of the {devices} local devices; got {hyper['num_envs']}")
    if algo == "ppo" and (hyper["batch_size"] * hyper["num_minibatches"]) % hyper["num_envs"]:
        raise ValueError(
            f"batch_size * num_minibatches must be a multiple of num_envs={hyper['num_envs']}; "
            f"got {hyper['batch_size']} * {hyper['num_minibatches']}"
        )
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
        "versions": _versions(),
    }


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    return {name: md.version(name) for name in ("jax", "brax", "flax", "optax", "quadsim-jax")}


def network_kwargs(algo: str, hyper: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments of brax's network factory for `algo`."""
    networks = quiet_import("brax.training.networks")
    kwargs = {name: tuple(hyper[name]) for name in NETWORK_FLAGS[algo]}
    if algo == "ppo":
        kwargs.update(
            distribution_type=hyper["distribution"],
            odd_policy=hyper["odd_policy"],
            per_axis_policy=hyper["per_axis_policy"],
            anchored_policy=hyper["anchored_policy"],
        )
        if hyper["distribution"] == "normal":  # a state-independent log-std parameter; the env clips to [-1, 1]
            kwargs.update(noise_std_type="log", init_noise_std=hyper["init_noise_std"])
    return {**kwargs, "activation": networks.ACTIVATION[hyper["activation"]]}


# Hyperparameters handed to brax's trainers under their own names.
_SHARED_TRAINER_FLAGS = ("num_timesteps", "discounting", "reward_scaling", "batch_size")
PPO_TRAINER_FLAGS = _SHARED_TRAINER_FLAGS + (
    "unroll_length", "num_minibatches", "num_updates_per_batch", "entropy_cost", "clipping_epsilon", "gae_lambda",
    "learning_rate_schedule", "desired_kl",
)
SAC_TRAINER_FLAGS = _SHARED_TRAINER_FLAGS + ("grad_updates_per_step", "tau", "min_replay_size", "max_replay_size")


def _pick(values: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    return {name: values[name] for name in names}


def trainer_kwargs(algo: str, hyper: dict[str, Any], episode_length: int) -> dict[str, Any]:
    """Keyword arguments of brax's `train` for `algo` from the resolved hyperparameters."""
    common = {
        "episode_length": episode_length,
        "num_envs": hyper["num_envs"],
        "learning_rate": hyper["learning_rate"],
        "normalize_observations": hyper["normalize_observations"],
        "num_evals": hyper["num_evals"],
        "num_eval_envs": hyper["num_eval_envs"],
        "deterministic_eval": True,
        "max_devices_per_host": hyper["max_devices_per_host"] or None,
    }
    if algo == "ppo":
        return {**common, **_pick(hyper, PPO_TRAINER_FLAGS), "max_grad_norm": hyper["max_grad_norm"] or None, "run_evals": True}
    if algo == "sac":
        return {**common, **_pick(hyper, SAC_TRAINER_FLAGS)}
    steps_per_update = hyper["num_envs"] * hyper["horizon_length"]
    return {
        **common,
        "policy_updates": max(1, math.ceil(hyper["num_timesteps"] / steps_per_update)),
        "horizon_length": hyper["horizon_length"],
        "max_gradient_norm": hyper["max_gradient_norm"],
        "use_schedule": hyper["use_schedule"],
        "schedule_decay": hyper["schedule_decay"],
    }


class Progress:
    """Progress lines: env steps, steps/s, the latest eval reward (paper's test) and the time left."""

    def __init__(self, algo: str, seed: int | str, total_steps: int, steps_per_unit: int | None = None):
        self.algo, self.seed, self.total = algo, seed, total_steps
        self.steps_per_unit = steps_per_unit
        self.start = time.perf_counter()
        self.first: float | None = None
        self.history: list[dict[str, float]] = []

    def __call__(self, step: int, metrics: dict[str, Any]) -> None:
        """brax `progress_fn`: records and prints one line."""
        now = time.perf_counter() - self.start
        steps = step * self.steps_per_unit if self.steps_per_unit else step
        rewards = np.reshape(np.asarray(metrics.get("eval/episode_reward", math.nan), dtype=np.float64), -1)
        reward = float(np.mean(rewards))
        sps = float(metrics.get("training/sps", math.nan))
        self.history.append(
            {"env_steps": steps, "eval_reward": reward, "eval_rewards": rewards.tolist(), "sps": sps, "wall_s": now}
        )
        if self.first is None:
            self.first = now
            print(f"  [{self.algo} seed {self.seed}] initial eval reward {reward:.3f} after {now:.1f} s; "
                  "compiling the training step...", flush=True)
            return
        rate = (steps - 0) / max(now - self.first, 1e-9)
        left = max(self.total - steps, 0) / rate if rate > 0 else math.nan
        print(
            f"  [{self.algo} seed {self.seed}] {steps:>10,d}/{self.total:,d} steps  {sps:>8,.0f} steps/s  "
            f"eval reward {reward:8.3f}  elapsed {now:5.1f} s  ~{left:4.0f} s left",
            flush=True,
        )


def train_seed(algo: str, config: dict[str, Any], seed: int, env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv):
    """Trains one seed with brax's trainer; returns (params, progress history, train wall seconds)."""
    hyper = config["hyperparameters"]
    module = quiet_import(f"brax.training.agents.{algo}.train")
    kwargs = trainer_kwargs(algo, hyper, env.episode_length)
    steps_per_unit = None
    if algo == "apg":  # brax's APG reports progress per epoch of updates
        updates_per_epoch = round(kwargs["policy_updates"] / max(hyper["num_evals"] - 1, 1))
        steps_per_unit = updates_per_epoch * hyper["num_envs"] * hyper["horizon_length"]
    progress = Progress(algo, seed, hyper["num_timesteps"], steps_per_unit)
    extra: dict[str, Any] = {}
    if config["resume"] is not None:
        extra["restore_checkpoint_path"] = str(checkpoint.resolve(config["resume"]))
    start = time.perf_counter()
    _, params, _ = module.train(
        environment=env,
        eval_env=eval_env,
        wrap_env_fn=wrap_for_training,
        network_factory=checkpoint.network_factory(algo, **network_kwargs(algo, hyper)),
        progress_fn=progress,
        seed=seed,
        **kwargs,
        **extra,
    )
    return params, progress.history, time.perf_counter() - start


def run(algo: str, config: dict[str, Any], out: pathlib.Path) -> dict[str, Any]:
    """Trains every seed, saves checkpoints, runs the paper's test and writes the results folder."""
    hyper = config["hyperparameters"]
    env = BraxQuadSimEnv(make(**config["env"]))
    eval_env = BraxQuadSimEnv(make_paper_eval(t_end=env.core.config.t_start + env.core.config.t_end))
    seeds = [config["seed"] + i for i in range(config["seeds"])]
    print(f"{algo.upper()} on QuadSim: {hyper['num_timesteps']:,d} env steps x {len(seeds)} seed(s), "
          f"{config['devices']} device(s), results in {out}", flush=True)
    print(f"eval reward: total reward of the deterministic policy on the paper's test over its first "
          f"{env.core.config.t_end - env.core.config.t_start:g} s (the training episode length)", flush=True)
    print("compiling (the first eval and the training step take a while on CPU)...", flush=True)
    if algo == "ppo" and len(seeds) > 1:
        progress = Progress(algo, f"{seeds[0]}..{seeds[-1]}", hyper["num_timesteps"])
        start = time.perf_counter()
        trained = ppo_seeds.train(env, eval_env, hyper, network_kwargs(algo, hyper), seeds, progress)
        wall = time.perf_counter() - start
        runs = [
            (params, [{**h, "eval_reward": h["eval_rewards"][i], "eval_rewards": None} for h in progress.history], wall)
            for i, params in enumerate(trained)
        ]
    else:
        runs = (train_seed(algo, config, seed, env, eval_env) for seed in seeds)
    policies, histories, walls, ckpts = [], [], [], []
    for seed, (params, history, wall) in zip(seeds, runs):
        folder = checkpoint.save(
            out / "checkpoint" / f"seed{seed}",
            hyper["num_timesteps"],
            params,
            algo,
            network_kwargs(algo, hyper),
            hyper["normalize_observations"],
            env.observation_size,
            env.action_size,
        )
        policies.append(checkpoint.load_policy(folder))
        histories.append(history)
        walls.append(wall)
        ckpts.append(str(folder))
        print(f"  [{algo} seed {seed}] trained in {wall:.1f} s (compilation included); checkpoint {folder}", flush=True)
    results = evaluate_seeds(algo, policies, config, out)
    summary = {
        "train_wall_s": walls,
        "checkpoints": ckpts,
        "progress": histories,
        "paper_test": _summaries(results["paper"]),
    }
    if "robust" in results:
        summary["robust_test"] = _summaries(results["robust"])
    (out / "metrics.json").write_text(json.dumps(_jsonable(summary), indent=2))
    plot_training_curves(histories, seeds, out / "training_curve.png", algo)
    return summary


def evaluate_seeds(algo: str, policies: list, config: dict[str, Any], out: pathlib.Path) -> dict[str, Any]:
    """The paper's test (and the robust test if asked) for every seed; tables, plot and printed table."""
    print(f"evaluating {len(policies)} policy(ies) on the paper's test, {len(evaluation.VARIANTS)} variants...", flush=True)
    per_seed = [evaluation.evaluate(policy) for policy in policies]
    paper = {variant: _combine([r[variant] for r in per_seed]) for variant in per_seed[0]}
    label = algo.upper() if len(policies) == 1 else f"{algo.upper()} ({len(policies)} seeds)"
    md_path, _ = evaluation.write_tables({label: paper}, str(out), stem="metrics")
    evaluation.plot_responses(
        {f"{algo.upper()} seed {config['seed'] + i}": {v: r[v].trajectory for v in r} for i, r in enumerate(per_seed)},
        str(out / "step_response.png"),
    )
    print("\nThe paper's test (x0 = [pi/4, 0...], reference [1, 0, 1, 0, 1, 0], 5 s); metrics on phi:\n")
    print(pathlib.Path(md_path).read_text())
    results = {"paper": paper}
    if config["eval_episodes"]:
        robust = [evaluation.evaluate_robust(p, num_episodes=config["eval_episodes"]) for p in policies]
        results["robust"] = {variant: _combine([r[variant] for r in robust]) for variant in robust[0]}
        evaluation.write_tables({label: results["robust"]}, str(out), stem="metrics_robust")
    return results


def _combine(results: list) -> Any:
    """One EvalResult whose metrics stack the seeds' (one value per seed and episode)."""
    if len(results) == 1:
        return results[0]
    values = {k: np.concatenate([np.reshape(r.metrics[k], -1) for r in results]) for k in results[0].metrics}
    return results[0]._replace(metrics=values, summary=evaluation.summarize(values))


def _summaries(results: dict[str, Any]) -> dict[str, Any]:
    return {
        variant: {
            "summary": {k: {"mean": m, "ci95": h, "n": n} for k, (m, h, n) in r.summary.items()},
            "values": {k: np.reshape(v, -1).tolist() for k, v in r.metrics.items()},
        }
        for variant, r in results.items()
    }


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


def plot_training_curves(histories: list, seeds: list[int], path: pathlib.Path, algo: str) -> None:
    """Eval reward (paper's test) against env steps, one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for seed, history in zip(seeds, histories):
        ax.plot([h["env_steps"] for h in history], [h["eval_reward"] for h in history], marker="o", label=f"seed {seed}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("total reward, paper's test")
    ax.set_title(f"{algo.upper()} training curve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(command: str, argv: list[str] | None = None) -> int:
    """`python -m train {ppo,sac,apg} [options]`."""
    if command not in ALGORITHMS:
        raise ValueError(f"command must be one of {ALGORITHMS}; got {command!r}")
    args = build_parser(command).parse_args(sys.argv[2:] if argv is None else argv)
    try:
        config = resolve(command, args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = pathlib.Path(args.out or os.path.join("runs", f"{command}-{stamp}")).absolute()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config, indent=2))
    if config["compilation_cache"]:
        # brax compiles its training epoch a second time on the epoch's own outputs (same program, inputs typed
        # differently): the cache turns that ~5 s recompilation, and a rerun's compilation, into a lookup.
        jax.config.update("jax_compilation_cache_dir", config["compilation_cache"])
    start = time.perf_counter()
    run(command, config, out)
    print(f"done in {time.perf_counter() - start:.1f} s; results in {out}", flush=True)
    return 0
