"""`python -m train {ppo,sac,apg}`: train on the vectorised env, save checkpoints, run the paper's test."""

from __future__ import annotations

import json
import math
import pathlib
import time
from typing import Any

import jax
import numpy as np

from quadsim_jax import (
    _brax_compat,  # noqa: F401  (imported before brax)
    evaluation,
)
from quadsim_jax.adapters.brax import BraxQuadSimEnv, wrap_for_training
from quadsim_jax.agents import checkpoint, ppo
from quadsim_jax.env import make, make_paper_eval
from quadsim_jax.evaluation import figures
from train import brax_flags
from train.cli import UsageError, jsonable, run_folder, run_main

# isort: split
from brax.training import networks as brax_networks


class Progress:
    """Prints one line per evaluation: env steps of the planned total, steps/s, eval reward, elapsed, ETA."""

    def __init__(self, algo: str, seeds: str, total_steps: int, steps_per_unit: int | None = None):
        self.algo, self.seeds, self.total = algo, seeds, total_steps
        self.steps_per_unit = steps_per_unit
        self.start = time.perf_counter()
        self.first: float | None = None
        self.history: list[dict[str, Any]] = []

    def entry(self, entry: dict[str, Any]) -> None:
        """Records and prints one history entry of `quadsim_jax.agents.ppo.train`."""
        self.history.append(entry)
        self._print(entry["env_steps"], float(np.mean(entry["eval_rewards"])), entry["sps"])

    def brax(self, step: int, metrics: dict[str, Any]) -> None:
        """brax `progress_fn`: records and prints one line."""
        steps = step * self.steps_per_unit if self.steps_per_unit else step
        rewards = np.reshape(np.asarray(metrics.get("eval/episode_reward", math.nan), np.float64), (1, -1))
        sps = float(metrics.get("training/sps", math.nan))
        training = {k: float(v) for k, v in metrics.items() if k.startswith("training/") and np.size(v) == 1}
        entry = {
            "env_steps": steps,
            "wall_s": time.perf_counter() - self.start,
            "eval_rewards": rewards.tolist(),
            "sps": sps,
            **training,
        }
        self.history.append(entry)
        self._print(steps, float(np.mean(rewards)), sps)

    def _print(self, steps: int, reward: float, sps: float) -> None:
        now = time.perf_counter() - self.start
        tag = f"  [{self.algo} seed {self.seeds}]"
        if self.first is None:
            self.first = now
            print(
                f"{tag} initial eval reward {reward:.3f} after {now:.1f} s; compiling the training step...", flush=True
            )
            return
        steps = min(steps, self.total)
        rate = steps / max(now - self.first, 1e-9)
        left = (self.total - steps) / rate if rate > 0 else math.nan
        print(
            f"{tag} {steps:>10,d}/{self.total:,d} steps  {sps:>8,.0f} steps/s  eval reward {reward:8.3f}  "
            f"elapsed {now:5.1f} s  ETA {left:4.0f} s",
            flush=True,
        )


def factory_kwargs(algo: str, hyper: dict[str, Any]) -> dict[str, Any]:
    """The network factory's keyword arguments, the activation as brax's function."""
    kwargs = brax_flags.network_kwargs(algo, hyper)
    return {**kwargs, "activation": brax_networks.ACTIVATION[kwargs["activation"]]}


def train_ppo(config: dict[str, Any], env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv, seeds: list[int]):
    """Every seed in one program (`quadsim_jax.agents.ppo.train`); returns [(params, history, wall s)]."""
    hyper = config["hyperparameters"]
    ppo_config = brax_flags.ppo_config(hyper)
    progress = Progress("ppo", _seed_label(seeds), ppo_config.total_steps)
    initial = None
    if config["resume"] is not None:
        initial = checkpoint.load(config["resume"])[2]
    start = time.perf_counter()
    result = ppo.train(env, eval_env, ppo_config, factory_kwargs("ppo", hyper), seeds, progress.entry, initial)
    wall = time.perf_counter() - start
    runs = []
    for i, params in enumerate(result.params):
        history = [_seed_entry(entry, i) for entry in result.history]
        runs.append((params, history, wall))
    return runs


def _seed_entry(entry: dict[str, Any], i: int) -> dict[str, Any]:
    out = {}
    for k, v in entry.items():
        out[k] = v[i] if isinstance(v, list) else v
    out["eval_reward"] = float(np.mean(out["eval_rewards"]))
    return out


def train_brax(algo: str, config: dict[str, Any], seed: int, env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv):
    """One seed with brax's own SAC or APG trainer; returns (params, history, wall s)."""
    import importlib

    hyper = config["hyperparameters"]
    module = importlib.import_module(f"brax.training.agents.{algo}.train")
    kwargs = brax_trainer_kwargs(algo, hyper, env.episode_length)
    steps_per_unit = None
    if algo == "apg":  # brax's APG reports progress per epoch of updates
        updates_per_epoch = round(kwargs["policy_updates"] / max(hyper["num_evals"] - 1, 1))
        steps_per_unit = updates_per_epoch * hyper["num_envs"] * hyper["horizon_length"]
    progress = Progress(algo, str(seed), hyper["num_timesteps"], steps_per_unit)
    extra: dict[str, Any] = {}
    if config["resume"] is not None:
        extra["restore_checkpoint_path"] = str(checkpoint.resolve(config["resume"]))
    start = time.perf_counter()
    _, params, _ = module.train(
        environment=env,
        eval_env=eval_env,
        wrap_env_fn=wrap_for_training,
        network_factory=checkpoint.network_factory(algo, **factory_kwargs(algo, hyper)),
        progress_fn=progress.brax,
        seed=seed,
        **kwargs,
        **extra,
    )
    history = [{**h, "eval_reward": float(np.mean(h["eval_rewards"]))} for h in progress.history]
    return params, history, time.perf_counter() - start


SAC_TRAINER_FLAGS = (
    "num_timesteps", "discounting", "reward_scaling", "grad_updates_per_step", "tau", "min_replay_size",
    "max_replay_size", "batch_size",
)  # fmt: skip
APG_TRAINER_FLAGS = ("horizon_length", "max_gradient_norm", "use_schedule", "schedule_decay")


def brax_trainer_kwargs(algo: str, hyper: dict[str, Any], episode_length: int) -> dict[str, Any]:
    """Keyword arguments of brax's SAC or APG `train` from the resolved hyperparameters."""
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
    if algo == "sac":
        return {**common, **{name: hyper[name] for name in SAC_TRAINER_FLAGS}}
    steps_per_update = hyper["num_envs"] * hyper["horizon_length"]
    policy_updates = max(1, math.ceil(hyper["num_timesteps"] / steps_per_update))
    return {**common, "policy_updates": policy_updates, **{name: hyper[name] for name in APG_TRAINER_FLAGS}}


def _seed_label(seeds: list[int]) -> str:
    return str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}..{seeds[-1]}"


def train_and_evaluate(algo: str, config: dict[str, Any], out: pathlib.Path) -> dict[str, Any]:
    """Trains every seed, saves checkpoints, runs the paper's test and writes the results folder."""
    hyper = config["hyperparameters"]
    env = BraxQuadSimEnv(make(**config["env"]))
    core = env.core.config
    eval_env = BraxQuadSimEnv(make_paper_eval(t_end=core.t_start + core.t_end))
    seeds = [config["seed"] + i for i in range(config["seeds"])]
    print(
        f"{algo.upper()} on QuadSim: {hyper['num_timesteps']:,d} env steps x {len(seeds)} seed(s), "
        f"{config['devices']} device(s), results in {out}",
        flush=True,
    )
    print(
        f"eval reward: total reward of the policy on the paper's test over its first "
        f"{core.t_end - core.t_start:g} s (the training episode length)",
        flush=True,
    )
    print("compiling (the first eval and the training step take a while on CPU)...", flush=True)
    if algo == "ppo":
        runs = train_ppo(config, env, eval_env, seeds)
    else:
        runs = [train_brax(algo, config, seed, env, eval_env) for seed in seeds]
    kwargs = brax_flags.network_kwargs(algo, hyper)
    policies, histories, walls, ckpts = [], [], [], []
    for seed, (params, history, wall) in zip(seeds, runs):
        folder = checkpoint.save(
            out / "checkpoint" / f"seed{seed}",
            int(history[-1]["env_steps"]),
            params,
            algo,
            {**kwargs, "activation": brax_networks.ACTIVATION[kwargs["activation"]]},
            hyper["normalize_observations"],
            env.observation_size,
            env.action_size,
        )
        policies.append(checkpoint.load_policy(folder))
        histories.append(history)
        walls.append(wall)
        ckpts.append(str(folder))
        print(f"  [{algo} seed {seed}] trained in {wall:.1f} s (compilation included); checkpoint {folder}", flush=True)
    results = evaluate_seeds(algo, policies, seeds, config, out)
    summary = {
        "train_wall_s": walls,
        "checkpoints": ckpts,
        "progress": histories,
        "paper_test": _summaries(results["paper"]),
    }
    if "robust" in results:
        summary["robust_test"] = _summaries(results["robust"])
    (out / "metrics.json").write_text(json.dumps(jsonable(summary), indent=2))
    labels = [f"seed {seed}" for seed in seeds]
    fig = evaluation.training_curve_figure(histories, labels, f"{algo.upper()} training curve")
    figures.save(fig, out / "training_curve.png")
    return summary


def evaluate_seeds(algo: str, policies: list, seeds: list[int], config: dict[str, Any], out: pathlib.Path):
    """The paper's test (and the robust test if asked) for every seed; tables, plot and printed table."""
    print(
        f"evaluating {len(policies)} policy(ies) on the paper's test, {len(evaluation.ALL_VARIANTS)} variants...",
        flush=True,
    )
    per_seed = [evaluation.evaluate(policy) for policy in policies]
    paper = {variant: _combine([r[variant] for r in per_seed]) for variant in per_seed[0]}
    label = algo.upper() if len(policies) == 1 else f"{algo.upper()} ({len(policies)} seeds)"
    md_path, _ = evaluation.write_tables({label: paper}, str(out), stem="metrics")
    evaluation.plot_responses(
        {f"{algo.upper()} seed {seed}": {v: r[v].trajectory for v in r} for seed, r in zip(seeds, per_seed)},
        str(out / "step_response.png"),
    )
    print("\nThe paper's test (x0 = [pi/4, 0...], reference [1, 0, 1, 0, 1, 0], 5 s); metrics on phi, theta, psi:\n")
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


def main(command: str, argv: list[str]) -> int:
    """`python -m train {ppo,sac,apg} [options]`."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str]) -> int:
    args = brax_flags.build_parser(command).parse_args(argv)
    config = brax_flags.resolve(command, args, jax.local_device_count())
    if config["resume"] is not None:
        try:
            checkpoint.resolve(config["resume"])
        except ValueError as error:
            raise UsageError(f"--resume: {error}") from None
    out = run_folder(args.out, command)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config, indent=2))
    if config["compilation_cache"]:
        jax.config.update("jax_compilation_cache_dir", config["compilation_cache"])
    start = time.perf_counter()
    train_and_evaluate(command, config, out)
    print(f"done in {time.perf_counter() - start:.1f} s; results in {out}", flush=True)
    return 0
