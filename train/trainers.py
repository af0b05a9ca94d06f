"""`python -m train {ppo,sac,apg}`: train on the vectorised env, save checkpoints, run the paper's test."""

from __future__ import annotations

import hashlib
import pathlib
import shutil
import time
from typing import Any, NamedTuple

import jax

from quadsim_jax.agents import apg, checkpoint, driver, ppo, sac, snapshot
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import SECTIONS, RunConfig, RunSettings
from train import distributed, flags, run_evaluation
from train.cli import (
    MARKER,
    TrainingDiverged,
    UsageError,
    claim_run_folder,
    read_json,
    relative,
    run_folder,
    run_kind,
    run_main,
    set_resume_advice,
    write_json,
)
from train.run_log import Progress, RunLog, consecutive

TRAINERS = {"ppo": ppo, "sac": sac, "apg": apg}


class SeedRun(NamedTuple):
    """One seed's training: final and best-validated params, the progress history and the wall time."""

    final: AgentParams
    best: AgentParams | None  # None where no evaluation's checkpoint was kept
    best_step: int | None
    history: list[dict[str, Any]]
    wall_s: float
    diverged: int | None = None  # env steps by which the params turned non-finite (None: they stayed finite)


def train_population(
    config: RunConfig,
    seeds: list[int],
    log: RunLog,
    initial: AgentParams | None = None,
    snapshots: pathlib.Path | None = None,
):
    """Every seed in one program: `quadsim_jax.agents.{ppo,sac,apg}.train`, with a snapshot in `snapshots` after
    every evaluation, from which a rerun of the same seeds and config goes on."""
    devices = len(driver.local_devices(config.trainer.max_devices_per_host))
    path = None if snapshots is None else snapshots / f"{_seeds_name(seeds)}.npz"
    tag = {"config": trained_part(config).to_dict(), "seeds": seeds, "devices": devices}
    start = None
    if path is not None and path.is_file():
        try:
            start = snapshot.load(path, tag)
        except ValueError as error:
            raise UsageError(str(error)) from None
    replayed = len(start.history) if start is not None else 0
    progress = Progress(config.algo, seeds, config.trainer.total_steps, log, config.trainer.num_eval_envs, replayed)
    save = None if path is None else (lambda state: snapshot.save(path, state, tag))
    begin = time.perf_counter()
    result = TRAINERS[config.algo].train(config, seeds, progress.entry, initial, snapshot=save, start=start)
    wall = time.perf_counter() - begin
    return [
        SeedRun(final, best, step, history, wall, diverged)
        for final, best, step, history, diverged in zip(
            result.params, result.best_params, result.best_steps, progress.seed_histories, result.diverged
        )
    ]


EVALUATION_SETTINGS = ("eval_episodes",)  # the run settings training does not depend on: a resume may change them


def trained_part(config: RunConfig) -> RunConfig:
    """`config` with its evaluation settings at their defaults: what a snapshot's arrays depend on."""
    return config.replace(run={name: getattr(RunSettings(), name) for name in EVALUATION_SETTINGS})


def _seeds_name(seeds: list[int]) -> str:
    """A snapshot's file name for `seeds`: `seeds-<first>-<last>` when consecutive, else a digest of the list."""
    if consecutive(seeds):
        return f"seeds-{seeds[0]}-{seeds[-1]}"
    return "seeds-" + hashlib.sha256(",".join(map(str, seeds)).encode()).hexdigest()[:16]


def train_seeds(config: RunConfig, seeds: list[int], out: pathlib.Path, initial: AgentParams | None):
    """This process's share of `seeds` trained, then every process's gathered: on process 0 the runs in seed
    order, the process of each, and the training log of them all; None on the other processes."""
    mine = distributed.share(seeds)
    log = RunLog(out if distributed.is_main() else None, agent=config.algo)
    if not mine:
        runs = []
    else:
        runs = train_population(config, mine, log, initial, out / SNAPSHOTS)
    process = distributed.process_index()
    gathered = distributed.gather([(seed, process, run) for seed, run in zip(mine, jax.device_get(runs))])
    if gathered is None:
        print(f"  [{config.algo}] trained seed(s) {', '.join(map(str, mine)) or 'none'}; process 0 writes the results")
        return None
    by_seed = {seed: (process, run) for part in gathered for seed, process, run in part}
    for seed in seeds:
        if seed not in mine:  # trained elsewhere: its progress joins the log now
            for entry in by_seed[seed][1].history:
                log.add(seed, entry)
    log.close()
    return [by_seed[seed][1] for seed in seeds], [by_seed[seed][0] for seed in seeds]


SNAPSHOTS = "snapshots"  # a run folder's training snapshots, removed once its results are written


def start_run_folder(out: pathlib.Path, config: RunConfig, options: flags.RunOptions) -> None:
    """On process 0: claims `out` (locked, refused if it holds a run unless overwriting or resuming it) and
    writes `config.json` (the run config) and `run.json` (its options, the process count and the versions)."""
    if distributed.is_main():
        claim_run_folder(out, config.algo, overwrite=options.overwrite, resume=options.resume == str(out))
        write_json(out / "config.json", config.to_dict())
        manifest = {**options.manifest(), "processes": distributed.process_count()}
        write_json(out / "run.json", manifest)


def train_and_evaluate(
    config: RunConfig, out: pathlib.Path, initial: AgentParams | None = None, paper_test: bool = True
) -> dict[str, Any] | None:
    """Trains every seed (from `initial` params if given), saves final and best checkpoints, runs the paper's
    test, writes the results folder.

    `paper_test=False` (the study, which evaluates the checkpoints itself) skips the paper's test and its figures.
    In a multi-process run each process trains its share of the seeds; process 0 writes everything and returns
    the summary, the others write nothing and return None."""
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
    trained = train_seeds(config, seeds, out, initial)
    phases = {"training": time.perf_counter() - clock}
    if trained is None:
        return None
    runs, processes = trained
    folders: dict[str, list[str]] = {"final": [], "best": []}
    for seed, run in zip(seeds, runs):
        for kind, params, step in (
            ("final", None if run.diverged is not None else run.final, run.history[-1]["env_steps"]),
            ("best", run.best, run.best_step),
        ):
            if params is None:
                continue
            directory = out / "checkpoint" / f"seed{seed}" / kind
            shutil.rmtree(directory, ignore_errors=True)  # a resumed run's earlier best: one step per folder
            folder = checkpoint.save(directory, int(step), params, config)
            folders[kind].append(relative(folder, out))
        if run.diverged is None:
            saved = out / folders["final"][-1]
            print(f"  [{algo} seed {seed}] trained in {run.wall_s:.1f} s (compilation included); {saved}")
    run_evaluation.write_training_curve(algo, seeds, runs, episodes, out)
    diverged = {seed: run.diverged for seed, run in zip(seeds, runs) if run.diverged is not None}
    if diverged:
        raise TrainingDiverged(
            "training diverged: the params of "
            + ", ".join(f"seed {seed} turned non-finite by env step {step:,d}" for seed, step in diverged.items())
            + " (try a lower --learning-rate or a gradient clip); the run stopped there, no results are reported, "
            f"and each seed's best finite checkpoint is in {out / 'checkpoint'}"
        )
    summary = {
        "train_wall_s": [run.wall_s for run in runs],
        "train_process": processes,
        "checkpoints": folders["final"],
        "best_checkpoints": folders["best"],
        "best_steps": [run.best_step for run in runs],
        "progress": [run.history for run in runs],
    }
    if paper_test:
        clock = time.perf_counter()
        paths = {kind: [out / folder for folder in folders[kind]] for kind in folders}
        policy_of = compiled_test.result() if compiled_test is not None else None
        results = run_evaluation.evaluate_checkpoints(algo, paths, config.run.eval_episodes, out, policy_of)
        phases["paper_test"] = time.perf_counter() - clock
        summary["paper_test"] = run_evaluation.summaries(results["final"]["paper"])
        if "best" in results:
            summary["paper_test_best"] = run_evaluation.summaries(results["best"]["paper"])
        if "robust" in results["final"]:
            summary["robust_test"] = run_evaluation.summaries(results["final"]["robust"])
        clock = time.perf_counter()
        run_evaluation.write_figures(algo, seeds, results["final"]["paper"], results["final"]["per_seed"], out)
        phases["figures"] = time.perf_counter() - clock
    summary["wall_s"] = phases
    write_json(out / "metrics.json", summary)
    shutil.rmtree(out / SNAPSHOTS, ignore_errors=True)
    return summary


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
    resumed = None if options.resume is None else pathlib.Path(options.resume)
    if resumed is not None and (run_kind(resumed) is not None or (resumed / "run.json").is_file()):
        config, options = _continuing(command, config, options, given)
    elif options.resume is not None:
        initial = _initial_params(command, config, options.resume)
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


RESTORE_CONFIG = "restore the run's config.json (every checkpoint holds a copy, run_config.json) or start a new run"


def _continuing(command: str, config: RunConfig, options: flags.RunOptions, given: set[str]):
    """`--resume RUN_FOLDER`: the config and options that continue that unfinished run in place, from its
    snapshots; raises UsageError for a finished run, another algorithm, or flags that change its config."""
    folder = pathlib.Path(options.resume).absolute()
    if options.out is not None and pathlib.Path(options.out).absolute() != folder:
        raise UsageError(f"--resume {folder} continues that run in place; drop --out or give the same folder")
    if run_kind(folder) is None:
        raise UsageError(f"--resume {folder} is not a run folder this package wrote (no {MARKER}); nothing to continue")
    if (folder / "metrics.json").is_file():
        raise UsageError(f"--resume {folder} is a finished run; nothing to continue (--overwrite retrains it)")
    path = folder / "config.json"
    data = read_json(path, advice=RESTORE_CONFIG)
    try:
        stored = RunConfig.from_dict(data).validate(jax.local_device_count())
    except (TypeError, ValueError) as error:
        raise UsageError(f"--resume {path}: {error}; {RESTORE_CONFIG}") from None
    if stored.algo != command:
        raise UsageError(
            f"--resume {folder} holds a run of {stored.algo}; continue it with python -m train {stored.algo}"
        )
    new, old = config.to_dict(), stored.to_dict()
    changed = sorted(
        name
        for section in SECTIONS
        for name in {*new[section], *old[section]} & given
        if new[section].get(name) != old[section].get(name) and not (section == "run" and name in EVALUATION_SETTINGS)
    )
    if changed:
        names = ", ".join("--" + name.replace("_", "-") for name in changed)
        raise UsageError(f"--resume {folder} continues that run with its own config; {names} would change it")
    evaluation = {name: getattr(config.run, name) for name in EVALUATION_SETTINGS if name in given}
    stored = stored.replace(run=evaluation)
    return stored, options._replace(out=str(folder), resume=str(folder))


def _initial_params(command: str, config: RunConfig, path: str) -> AgentParams:
    """`--resume CHECKPOINT`: its params, to start every seed from; UsageError for another algorithm or network."""
    try:
        resumed = checkpoint.load(path)
    except ValueError as error:
        raise UsageError(f"--resume: {error}") from None
    if resumed.algo != command:
        raise UsageError(f"--resume must name a {command} checkpoint; {path} holds a {resumed.algo} one")
    if resumed.config is not None and resumed.config.network != config.network:
        raise UsageError(
            f"--resume {path} holds networks of other settings ({resumed.config.network}) than this run's "
            f"({config.network}); give the network flags it was trained with"
        )
    return resumed.params
