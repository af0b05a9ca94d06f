"""`python -m train {ppo,sac,apg}`: train on the vectorised env, save checkpoints, run the paper's test."""

from __future__ import annotations

import pathlib
import shutil
import time
from typing import Any

import jax

from quadsim_jax.agents import driver
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import RunConfig
from train import distributed, flags, run_checkpoints, run_evaluation, trainer_folders, training
from train.cli import UsageError, run_folder, run_main, set_resume_advice, write_json
from train.trainer_folders import start_run_folder


def main(command: str, argv: list[str]) -> int:
    """`python -m train {ppo,sac,apg} [options]`."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str]) -> int:
    args = flags.build_parser(command).parse_args(argv)
    given = flags.given_flags(command, argv)
    with distributed.session(args):  # before anything starts JAX
        return _run(command, args, given)


def _run(command: str, args, given: set[str]) -> int:
    config, options = flags.resolve(command, args, jax.local_device_count())
    initial = None
    if options.resume is not None and trainer_folders.is_run_folder(pathlib.Path(options.resume)):
        config, options = trainer_folders.continuing(command, config, options, given)
    elif options.resume is not None:
        initial = trainer_folders.initial_params(command, config, options.resume)
    try:
        driver.check_memory(config, distributed.share_size(config.run.seeds))
        run_evaluation.check_evaluation_memory(config)
    except ValueError as error:
        raise UsageError(str(error)) from None
    out = pathlib.Path(distributed.broadcast(str(run_folder(options.out, command))))  # process 0's folder
    start_run_folder(out, config, options)
    set_resume_advice(f"python -m train {command} --resume {out} goes on from its last snapshot")
    flags.use_compilation_cache(options.compilation_cache)
    start = time.perf_counter()
    summary = train_and_evaluate(config, out, initial)
    if summary is not None:
        phases = ", ".join(f"{name.replace('_', ' ')} {seconds:.1f} s" for name, seconds in summary["wall_s"].items())
        print(f"done in {time.perf_counter() - start:.1f} s ({phases}); results in {out}", flush=True)
    return 0


def train_and_evaluate(
    config: RunConfig, out: pathlib.Path, initial: AgentParams | None = None, paper_test: bool = True
) -> dict[str, Any] | None:
    """Trains every seed into `out`, saves checkpoints, runs the paper's test: process 0's summary, else None."""
    algo, seeds, episodes = config.algo, config.run.seed_list, config.trainer.num_eval_envs
    total, asked = config.trainer.total_steps, config.trainer.num_timesteps
    rounded = f" (num_timesteps {asked:,d} rounded to whole updates)" if total != asked else ""
    print(
        f"{algo.upper()} on QuadSim: {total:,d} env steps{rounded} x {len(seeds)} seed(s), "
        f"{len(driver.local_devices(config.trainer.max_devices_per_host))} device(s){distributed.describe(seeds)}, "
        f"results in {out}",
        flush=True,
    )
    print(
        f"validation reward: the mean total reward over a battery of {episodes} episodes "
        f"({config.env.t_end - config.env.t_start:g} s, random references and initial attitudes), harder than the "
        "paper's step test, which runs after training",
        flush=True,
    )
    print("compiling (the first eval and the training step take a while on CPU)...", flush=True)
    clock = time.perf_counter()
    evaluates = paper_test and distributed.is_main()
    compiled_test = run_evaluation.compile_paper_test(config, len(seeds)) if evaluates else None
    trained = training.train_seeds(config, seeds, out, initial)
    phases = {"training": time.perf_counter() - clock}
    if trained is None:
        return None
    runs, processes = trained
    folders = run_checkpoints.save(config, seeds, runs, out)
    run_evaluation.write_training_curve(algo, seeds, runs, episodes, out)
    run_checkpoints.check_finite(seeds, runs, out)
    summary = {
        "train_wall_s": [run.wall_s for run in runs],
        "train_process": processes,
        "checkpoints": folders["final"],
        "best_checkpoints": folders["best"],
        "best_steps": [run.best_step for run in runs],
        "progress": [run.history for run in runs],
    }
    if paper_test:
        entries, timings = run_evaluation.paper_test(config, folders, out, compiled_test)
        summary.update(entries)
        phases.update(timings)
    summary["wall_s"] = phases
    write_json(out / "metrics.json", summary)
    shutil.rmtree(out / training.SNAPSHOTS, ignore_errors=True)
    return summary
