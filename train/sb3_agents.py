"""`python -m train sb3`: the paper's Stable-Baselines3 agents (PPO, SAC, TD3, A2C, DDPG) through the adapter."""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import time
import warnings
from typing import Any

import jax
import numpy as np

from quadsim_jax import evaluation, files, make, memory
from quadsim_jax import variants as variants_lib
from quadsim_jax.env import ACTION_SIZE
from quadsim_jax.evaluation.metrics import METRICS
from quadsim_jax.rollout import Policy
from train import flags
from train.cli import (
    HelpFormatter,
    Parser,
    UsageError,
    claim_run_folder,
    parse_variants,
    run_folder,
    run_main,
    split_list,
    write_json,
)
from train.run_log import RunLog, eval_summary

ALGORITHMS = {"ppo": "PPO", "sac": "SAC", "td3": "TD3", "a2c": "A2C", "ddpg": "DDPG"}
PAPER_TIMESTEPS = 2_000_000
DEFAULT_TIMESTEPS = 5_000


def sb3_policy(model: Any) -> Policy:
    """An SB3 model's deterministic `predict` as a `Policy`, jittable and vmappable (`jax.pure_callback`)."""

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return np.asarray(action, dtype=obs.dtype).reshape(obs.shape[:-1] + (ACTION_SIZE,))

    def apply(state, obs):
        result = jax.ShapeDtypeStruct(obs.shape[:-1] + (ACTION_SIZE,), obs.dtype)
        return jax.pure_callback(act, result, obs, vmap_method="broadcast_all"), state

    return Policy(init=lambda key: (), apply=apply)


def build_parser(command: str = "sb3") -> argparse.ArgumentParser:
    """The command's options."""
    parser = Parser(
        prog=f"python -m train {command}", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--algos", default=",".join(ALGORITHMS), help="comma-separated agents (default all)")
    parser.add_argument(
        "--timesteps",
        type=int,
        default=DEFAULT_TIMESTEPS,
        help="env steps per agent (SAC, TD3 and DDPG train ~70 steps/s on a 2-core CPU, so the default takes about "
        "5 minutes for all five agents)",
    )
    parser.add_argument(
        "--paper-budget",
        action="store_true",
        help=f"train {PAPER_TIMESTEPS:,d} steps per agent as the paper did (about 8 hours per off-policy agent on a "
        "2-core CPU); overrides --timesteps",
    )
    parser.add_argument("--num-envs", type=int, default=1, help="envs in the training VecEnv")
    flag = argparse.BooleanOptionalAction
    parser.add_argument("--nonlinear", action=flag, default=True, help="train on the nonlinear model")
    parser.add_argument("--stochastic", action=flag, default=False, help="train with noise")
    parser.add_argument("--seed", type=int, default=0, help="seed of training and evaluation")
    parser.add_argument("--out", default=None, help="output folder (default: a new runs/sb3-<timestamp>)")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace the sb3 run that --out holds (refused without it)"
    )
    parser.add_argument("--progress-bar", action=flag, default=True, help="SB3's progress bar while an agent trains")
    parser.add_argument(
        "--eval-only", action="store_true", help="load <out>/<algo>.zip (an sb3 run's --out) instead of training"
    )
    parser.add_argument(
        "--variants", default=",".join(variants_lib.NAMES), help="comma-separated variants of the paper's test"
    )
    parser.add_argument("--robust", type=int, default=0, metavar="N", help="N random episodes per variant")
    parser.add_argument("--timing-repeats", type=int, default=3, help="timed calls per episode (median)")
    parser.add_argument("--device", default="cpu", help="torch device for the agents")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch CPU threads (small MLPs)")
    return parser


def _validate(args: argparse.Namespace) -> tuple[list[str], tuple[str, ...]]:
    algos = split_list(args.algos)
    unknown = [a for a in algos if a not in ALGORITHMS]
    if unknown or not algos:
        raise UsageError(f"--algos must be among {', '.join(ALGORITHMS)}; got {args.algos!r}")
    variants = parse_variants(args.variants)
    if args.timesteps < 1:
        raise UsageError(f"--timesteps must be a positive number of env steps; got {args.timesteps}")
    if args.num_envs < 1:
        raise UsageError(f"--num-envs must be at least 1; got {args.num_envs}")
    if args.robust < 0 or args.robust == 1:
        raise UsageError(f"--robust must be 0 (off) or at least 2 episodes; got {args.robust}")
    if args.robust:
        try:  # before any agent trains
            evaluation.check_memory(args.robust, len(algos), advice="lower --robust", variants=variants)
        except ValueError as error:
            raise UsageError(str(error)) from None
    if not 1 <= args.torch_threads <= TORCH_INT:
        raise UsageError(f"--torch-threads must be in [1, {TORCH_INT:,d}]; got {args.torch_threads}")
    if args.timing_repeats < 1:
        raise UsageError(f"--timing-repeats must be at least 1 (timed calls per episode); got {args.timing_repeats}")
    try:  # the VecEnv's states alone (a lower bound), before anything is allocated
        env = make(nonlinear=args.nonlinear, stochastic=args.stochastic)
        states = args.num_envs * memory.tree_bytes(jax.eval_shape(env.reset, jax.random.PRNGKey(0)))
        memory.check_fits(states, f"a VecEnv of {args.num_envs:,d} envs", "lower --num-envs")
    except ValueError as error:
        raise UsageError(str(error)) from None
    why = "env i of the --num-envs envs trains from seed + i, each a 32-bit jax.random.PRNGKey of its own"
    flags.check_seed(args.seed, "--seed", args.num_envs, why)
    return algos, variants


TORCH_INT = 2**31 - 1  # torch takes a thread count as a C int


def check_device(text: str) -> None:
    """Raises UsageError unless torch can use the device `--device` names ('auto': SB3's choice, CUDA if any)."""
    import torch

    if text == "auto":
        return
    try:
        device = torch.device(text)
    except (RuntimeError, ValueError, TypeError) as error:
        raise UsageError(
            f"--device must be auto or a torch device such as cpu, cuda or cuda:1; got {text!r} ({_first_line(error)})"
        ) from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {text}: torch sees no CUDA device here (torch.cuda.is_available() is False)")
    try:
        torch.zeros(1, device=device)
    except Exception as error:  # noqa: BLE001 - torch raises RuntimeError, AssertionError, ... for an unusable device
        raise UsageError(f"--device {text}: torch cannot use it here ({_first_line(error)})") from None


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


VALIDATION_EPISODES = 32
EVALUATIONS = 6  # validation reports over a training run, the first before training


def validation_callback(algo: str, args: argparse.Namespace, log: RunLog):
    """An SB3 callback scoring the policy into `log` on 32 fixed episodes, `EVALUATIONS` times from start to end."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    from quadsim_jax.adapters.sb3 import QuadSimVecEnv

    battery = QuadSimVecEnv(
        VALIDATION_EPISODES, nonlinear=args.nonlinear, stochastic=args.stochastic, random_initial_attitude=True
    )
    every = max(1, args.timesteps // (EVALUATIONS - 1))

    class Validate(BaseCallback):
        def _on_training_start(self) -> None:
            self.start, self.last = time.perf_counter(), None
            self._report()

        def _on_step(self) -> bool:
            if self.num_timesteps - (self.last or 0) >= every:
                self._report()
            return True

        def _on_training_end(self) -> None:
            if self.last != self.num_timesteps:
                self._report()

        def _report(self) -> None:
            battery.seed(0)  # the same episodes every time
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "not wrapped with a Monitor": the env reports them
                rewards, _ = evaluate_policy(
                    self.model, battery, VALIDATION_EPISODES, deterministic=True, return_episode_rewards=True
                )
            mean, half, n = eval_summary(rewards)
            wall = time.perf_counter() - self.start
            training = {f"training/{k}": v for k, v in self.model.logger.name_to_value.items() if np.isscalar(v)}
            entry = {"env_steps": self.num_timesteps, "wall_s": wall, "sps": self.num_timesteps / max(wall, 1e-9),
                     "eval_mean": mean, "eval_ci95": half, "eval_episodes": n, **training}  # fmt: skip
            log.add(args.seed, entry, agent=algo)
            self.last = self.num_timesteps

    return Validate()


def whole_collections(model: Any, timesteps: int) -> tuple[int, str]:
    """`timesteps` rounded up to whole SB3 collections (which `learn` trains anyway), and that unit's name."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    envs = model.n_envs
    if isinstance(model, OnPolicyAlgorithm):
        per, unit = model.n_steps * envs, f"rollouts of {model.n_steps:,d} steps x {envs} envs"
    else:
        per, unit = envs, f"steps of all {envs} envs"
    return -(-timesteps // per) * per, unit


def train_agent(algo: str, args: argparse.Namespace, log: RunLog) -> tuple[Any, dict[str, Any]]:
    """Trains one agent with SB3 defaults on the VecEnv; returns the model and a training summary."""
    import stable_baselines3
    from stable_baselines3.common.logger import Logger

    from quadsim_jax.adapters.sb3 import QuadSimVecEnv

    venv = QuadSimVecEnv(args.num_envs, nonlinear=args.nonlinear, stochastic=args.stochastic)
    venv.seed(args.seed)
    algorithm = getattr(stable_baselines3, ALGORITHMS[algo])
    model = algorithm("MlpPolicy", venv, seed=args.seed, device=args.device)
    # SB3's default logger makes an empty /tmp/SB3-<time> folder per run even when it writes nothing (verbose 0).
    model.set_logger(Logger(folder=None, output_formats=[]))
    start = time.perf_counter()
    total, unit = whole_collections(model, args.timesteps)
    rounded = f" ({args.timesteps:,d} rounded up to whole {unit})" if total != args.timesteps else ""
    print(f"{algo}: training {total:,d} steps{rounded}...", flush=True)
    callback = validation_callback(algo, args, log)
    model.learn(total_timesteps=total, progress_bar=args.progress_bar, callback=callback)
    seconds = time.perf_counter() - start
    returns = [episode["r"] for episode in model.ep_info_buffer]
    summary = {
        "timesteps": int(model.num_timesteps),
        "train_seconds": seconds,
        "env_steps_per_s": model.num_timesteps / seconds,
        "last_episodes": len(returns),
        "mean_episode_return": float(np.mean(returns)) if returns else None,
    }
    return model, summary


def main(command: str = "sb3", argv: list[str] | None = None) -> int:
    """Trains (or loads) the selected agents, evaluates them and writes tables, figure and a summary."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str] | None) -> int:
    args = build_parser(command).parse_args(argv)
    if args.paper_budget:
        args.timesteps = PAPER_TIMESTEPS
    algos, variants = _validate(args)
    args.out = str(run_folder(args.out, command))
    try:
        import stable_baselines3
        import torch
    except ModuleNotFoundError as missing:
        raise UsageError(
            f"python -m train {command} needs Stable-Baselines3 and torch ({missing.name} is not installed): "
            'pip install -e ".[sb3]"'
        ) from None

    check_device(args.device)
    torch.set_num_threads(args.torch_threads)

    claim_run_folder(pathlib.Path(args.out), command, overwrite=args.overwrite, resume=args.eval_only)
    log = RunLog(pathlib.Path(args.out))
    key = jax.random.PRNGKey(args.seed)
    results, robust, training = {}, {}, {}
    for algo in algos:
        path = os.path.join(args.out, f"{algo}.zip")
        if args.eval_only:
            if not os.path.exists(path):
                raise UsageError(f"--eval-only needs a saved agent at {path}")
            model = getattr(stable_baselines3, ALGORITHMS[algo]).load(path, device=args.device)
        else:
            model, training[algo] = train_agent(algo, args, log)
            with files.atomic_path(path) as temporary:  # SB3 keeps a name that has a suffix as it is
                model.save(temporary)
            done = training[algo]
            print(f"{algo}: trained {done['timesteps']} steps in {done['train_seconds']:.1f} s")
        name = ALGORITHMS[algo]
        policy = sb3_policy(model)
        results[name] = evaluation.evaluate(policy, key, variants, timing_repeats=args.timing_repeats)
        animated = "nonlinear-deterministic" if "nonlinear-deterministic" in variants else variants[0]
        gif = os.path.join(args.out, f"attitude_{algo}.gif")
        evaluation.attitude_gif(results[name][animated].trajectory, gif, caption=f"{name}, paper's test, {animated}")
        for variant, result in results[name].items():
            cells = ", ".join(f"{m}={result.summary[m][0]:.4g}" for m in METRICS)
            print(f"{name:>5} | {variant:<24} | {cells}", flush=True)
        if any(math.isnan(r.summary["rise_time"][0]) for r in results[name].values()):
            short = f"; {args.timesteps:,d} steps is a smoke test (--paper-budget trains the paper's 2 M)"
            note = short if args.timesteps < PAPER_TIMESTEPS else ""
            print(f"{name:>5} | nan: the episode diverged (a rate left its soft limit: no rise or settling){note}")
        if args.robust:
            robust[name] = evaluation.evaluate_robust(policy, key, args.robust, variants)
    paths = list(evaluation.write_tables(results, args.out, "comparison"))
    trajectories = {name: {v: r.trajectory for v, r in per.items()} for name, per in results.items()}
    paths.append(evaluation.plot_responses(trajectories, os.path.join(args.out, "figure2.png")))
    if robust:
        paths += evaluation.write_tables(robust, args.out, "robust")
    log.close()
    summary_path = os.path.join(args.out, "training.json")
    write_json(pathlib.Path(summary_path), {"settings": vars(args), "training": training})
    paths.append(summary_path)
    print("wrote " + ", ".join(paths))
    return 0
