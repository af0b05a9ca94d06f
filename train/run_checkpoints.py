"""A trained run's checkpoints: every seed's final and best params saved into its run folder, a diverged run refused."""

from __future__ import annotations

import pathlib
import shutil

from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.configs import RunConfig
from train.cli import TrainingDiverged, relative
from train.training import SeedRun


def save(config: RunConfig, seeds: list[int], runs: list[SeedRun], out: pathlib.Path) -> dict[str, list[str]]:
    """Saves each seed's final (if finite) and best params under `out/checkpoint`: per kind, their relative folders."""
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
            print(f"  [{config.algo} seed {seed}] trained in {run.wall_s:.1f} s (compilation included); {saved}")
    return folders


def check_finite(seeds: list[int], runs: list[SeedRun], out: pathlib.Path) -> None:
    """Raises TrainingDiverged naming every seed whose params turned non-finite, and where its best finite ones are."""
    diverged = {seed: run.diverged for seed, run in zip(seeds, runs) if run.diverged is not None}
    if diverged:
        raise TrainingDiverged(
            "training diverged: the params of "
            + ", ".join(f"seed {seed} turned non-finite by env step {step:,d}" for seed, step in diverged.items())
            + " (try a lower --learning-rate or a gradient clip); the run stopped there, no results are reported, "
            f"and each seed's best finite checkpoint is in {out / 'checkpoint'}"
        )
