"""`python -m train {ppo,sac,apg}`: train on the vectorised env, save checkpoints, run the paper's test."""

from __future__ import annotations

import concurrent.futures
import hashlib
import math
import pathlib
import shutil
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np

from quadsim_jax import evaluation, render
from quadsim_jax.agents import apg, checkpoint, driver, ppo, sac, snapshot
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import SECTIONS, RunConfig
from quadsim_jax.evaluation import figures
from train import distributed, flags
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

VALIDATION_CURVE_LABEL = "validation reward\n({episodes} episodes, mean ± 95 % CI)"  # the training curve's y-axis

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
    trained = config.replace(run={"eval_episodes": 0})  # what the snapshot's arrays depend on: not the evaluation
    tag = {"config": trained.to_dict(), "seeds": seeds, "devices": devices}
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
    compiled_test = _compile_paper_test(config, len(seeds)) if paper_test and distributed.is_main() else None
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
    write_training_curve(algo, seeds, runs, episodes, out)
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
        results = evaluate_checkpoints(algo, paths, config.run.eval_episodes, out, policy_of)
        phases["paper_test"] = time.perf_counter() - clock
        summary["paper_test"] = _summaries(results["final"]["paper"])
        if "best" in results:
            summary["paper_test_best"] = _summaries(results["best"]["paper"])
        if "robust" in results["final"]:
            summary["robust_test"] = _summaries(results["final"]["robust"])
        clock = time.perf_counter()
        write_figures(algo, seeds, results["final"]["paper"], results["final"]["per_seed"], out)
        phases["figures"] = time.perf_counter() - clock
    summary["wall_s"] = phases
    write_json(out / "metrics.json", summary)
    shutil.rmtree(out / SNAPSHOTS, ignore_errors=True)
    return summary


def _compile_paper_test(config: RunConfig, seeds: int) -> concurrent.futures.Future:
    """The paper's test compiled in a thread while training compiles and runs, for the final and best checkpoints
    of `seeds` seeds of `config`: a future of the `policy_of` whose programs `evaluate_population` then keeps."""

    def compile_test():
        policy_of, params = checkpoint.population_like(config, 2 * seeds)
        evaluation.evaluate_population(policy_of, params, timing_repeats=1)
        return policy_of

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="paper-test")
    future = pool.submit(compile_test)
    pool.shutdown(wait=False)  # the thread ends with its task
    return future


def write_training_curve(algo, seeds, runs, episodes: int, out: pathlib.Path) -> None:
    """The validation reward of every seed over training."""
    labels = [f"seed {seed}" for seed in seeds]
    ylabel = VALIDATION_CURVE_LABEL.format(episodes=episodes)
    curve = evaluation.training_curve_figure([run.history for run in runs], labels, f"{algo.upper()} training", ylabel)
    figures.save(curve, out / "training_curve.png")


def write_figures(algo, seeds, paper, per_seed, out: pathlib.Path) -> None:
    """The attitude animation, the three-axis step response and Figure 2 of the final policies; the GIF is encoded
    in a thread while matplotlib draws the figures."""
    variant = "nonlinear-deterministic"
    caption = f"{algo.upper()} seed {seeds[0]} (final), paper's test, {variant}"
    frames, fps = evaluation.attitude_frames(paper[variant].trajectory, caption=caption)
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="gif") as pool:
        gif = pool.submit(render.save_gif, frames, out / "attitude.gif", fps)
        title = f"{algo.upper()} (final), the paper's step test, {variant}"
        responses = {f"{algo.upper()} seed {seed}": r[variant].trajectory for seed, r in zip(seeds, per_seed)}
        figures.save(evaluation.step_response_figure(responses, title), out / "step_response.png")
        per_variant = {
            f"{algo.upper()} seed {seed}": {v: r[v].trajectory for v in r} for seed, r in zip(seeds, per_seed)
        }
        evaluation.plot_responses(per_variant, str(out / "figure2.png"))
        gif.result()


def evaluate_checkpoints(
    algo: str, folders: dict[str, list], eval_episodes: int, out: pathlib.Path, policy_of: Callable | None = None
):
    """The paper's test for every seed's checkpoint of each kind ("final", "best"), all in one program per variant,
    and the robust test of `eval_episodes` episodes (if any) for the final ones; tables and printout. `policy_of`
    (`checkpoint.population_like`'s, of the checkpoints' run config) runs the programs compiled for it."""
    kinds = [kind for kind in folders if folders[kind]]
    count = {kind: len(folders[kind]) for kind in kinds}
    seeds = max(count.values())
    print(
        f"evaluating the {' and '.join(kinds)} policies of {seeds} seed(s) on the paper's test, 4 variants...",
        flush=True,
    )
    loaded_policy_of, params = checkpoint.load_population([path for kind in kinds for path in folders[kind]])
    policy_of = loaded_policy_of if policy_of is None else policy_of
    members = evaluation.members(evaluation.evaluate_population(policy_of, params))
    label = {kind: f"{algo.upper()} {kind}" + (f" ({n} seeds)" if n > 1 else "") for kind, n in count.items()}
    results = {}
    for kind in kinds:
        per_seed, members = members[: count[kind]], members[count[kind] :]
        paper = {variant: _combine([r[variant] for r in per_seed]) for variant in per_seed[0]}
        md_path, _ = evaluation.write_tables({label[kind]: paper}, str(out), stem=_stem(kind))
        if kind == "final":
            print_summary(label[kind], paper, md_path)
        results[kind] = {"paper": paper, "per_seed": per_seed}
    if eval_episodes and "final" in results:
        final = jax.tree.map(lambda leaf: leaf[: count["final"]], params)
        robust = evaluation.members(evaluation.evaluate_robust_population(policy_of, final, num_episodes=eval_episodes))
        results["final"]["robust"] = {variant: _combine([r[variant] for r in robust]) for variant in robust[0]}
        evaluation.write_tables({label["final"]: results["final"]["robust"]}, str(out), stem="metrics_robust")
    return results


def _stem(kind: str) -> str:
    return "metrics" if kind == "final" else f"metrics_{kind}"


def print_summary(label: str, paper: dict[str, Any], md_path: str) -> None:
    """The paper's test in a few lines: the total reward, settling and overshoot of each variant."""
    print(f"{label} on the paper's test (mean +- 95 % CI half-width; every metric and axis: {md_path}):")
    for variant, result in paper.items():
        cells = []
        for name, unit in (("total_reward", ""), ("settling_time", " s"), ("overshoot", " %")):
            mean, half, _ = result.summary[name]
            interval = f" +- {half:.3g}" if math.isfinite(half) else ""
            cells.append(f"{name.replace('_', ' ')} {mean:.4g}{interval}{unit}")
        print(f"  {variant:<24} " + ", ".join(cells), flush=True)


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
        check_evaluation_memory(config)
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
EVALUATION_SETTINGS = {("run", "eval_episodes")}  # what a resumed run may change: it trains nothing


def check_evaluation_memory(config: RunConfig, paper_test: bool = True) -> None:
    """Raises ValueError, before training, if the evaluation after it cannot fit here: the paper's test of every
    seed's final and best checkpoints (`paper_test`) and the robust test of `run.eval_episodes` episodes."""
    seeds, episodes = config.run.seeds, config.run.eval_episodes
    if paper_test:
        evaluation.check_memory(1, 2 * seeds, advice="train fewer --seeds", robust=False)
    if episodes:
        evaluation.check_memory(episodes, seeds, advice="lower --eval-episodes (--resume takes another value)")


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
        if new[section].get(name) != old[section].get(name) and (section, name) not in EVALUATION_SETTINGS
    )
    if changed:
        names = ", ".join("--" + name.replace("_", "-") for name in changed)
        raise UsageError(f"--resume {folder} continues that run with its own config; {names} would change it")
    evaluation = {name: getattr(config.run, name) for section, name in EVALUATION_SETTINGS if name in given}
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
