"""A run's seeds trained: this process's share in one program, resumable from its snapshots, gathered on process 0."""

from __future__ import annotations

import hashlib
import pathlib
import time
from typing import Any, NamedTuple

import jax

from quadsim_jax.agents import apg, driver, ppo, sac, snapshot
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import RunConfig, RunSettings
from train import distributed
from train.cli import UsageError
from train.run_log import Progress, RunLog, consecutive

TRAINERS = {"ppo": ppo, "sac": sac, "apg": apg}
SNAPSHOTS = "snapshots"  # a run folder's training snapshots, removed once its results are written
EVALUATION_SETTINGS = ("eval_episodes",)  # the run settings training does not depend on: a resume may change them


class SeedRun(NamedTuple):
    """One seed's training: final and best-validated params, the progress history and the wall time."""

    final: AgentParams
    best: AgentParams | None  # None where no evaluation's checkpoint was kept
    best_step: int | None
    history: list[dict[str, Any]]
    wall_s: float
    diverged: int | None = None  # env steps by which the params turned non-finite (None: they stayed finite)


def trained_part(config: RunConfig) -> RunConfig:
    """`config` with its evaluation settings at their defaults: what a snapshot's arrays depend on."""
    return config.replace(run={name: getattr(RunSettings(), name) for name in EVALUATION_SETTINGS})


def train_population(
    config: RunConfig,
    seeds: list[int],
    log: RunLog,
    initial: AgentParams | None = None,
    snapshots: pathlib.Path | None = None,
) -> list[SeedRun]:
    """Every seed of `seeds` in one program, with a snapshot in `snapshots` after every evaluation to go on from."""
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


def _seeds_name(seeds: list[int]) -> str:
    """A snapshot's file name for `seeds`: `seeds-<first>-<last>` when consecutive, else a digest of the list."""
    if consecutive(seeds):
        return f"seeds-{seeds[0]}-{seeds[-1]}"
    return "seeds-" + hashlib.sha256(",".join(map(str, seeds)).encode()).hexdigest()[:16]


def train_seeds(
    config: RunConfig, seeds: list[int], out: pathlib.Path, initial: AgentParams | None
) -> tuple[list[SeedRun], list[int]] | None:
    """This process's share of `seeds` trained; on process 0 every seed's run in order and its process, else None."""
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
