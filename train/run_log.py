"""The record of a training run: `training_log.csv` (one row per progress report and seed) and TensorBoard events."""

from __future__ import annotations

import csv
import math
import os
import pathlib
from typing import Any

import numpy as np

from quadsim_jax.evaluation import statistics

BASE_COLUMNS = ("agent", "seed", "env_steps", "wall_s", "sps", "eval_mean", "eval_ci95", "eval_episodes")


def eval_summary(rewards: Any) -> tuple[float, float, int]:
    """Mean, Student-t 95 % CI half-width and count of one evaluation's (finite) episode rewards."""
    mean, low, high = statistics.mean_ci(rewards)
    return mean, (high - low) / 2, int(np.isfinite(np.asarray(rewards, np.float64)).sum())


class RunLog:
    """Appends progress reports to `<out>/training_log.csv` and `<out>/tensorboard/seed<S>/` event files
    (with `out=None`, a process that writes no outputs, it only keeps the rows); `agent` fills the csv's agent
    column of a run folder that trains one."""

    def __init__(self, out: pathlib.Path | None, agent: str = ""):
        self.agent = agent
        self.rows: list[dict[str, Any]] = []
        self._writers: dict[tuple[str, int], Any] = {}
        self.path = None if out is None else out / "training_log.csv"
        if out is not None:
            from tensorboardX import SummaryWriter

            self._board = out / "tensorboard"
            self._writer_type = SummaryWriter

    def add(self, seed: int, entry: dict[str, Any], agent: str = "") -> None:
        """Records one seed's progress entry (env_steps, wall_s, sps, eval_mean/ci95/episodes, training/*);
        `agent` names the agent where one run folder trains several."""
        mean, half, n = entry["eval_mean"], entry["eval_ci95"], entry["eval_episodes"]
        row = {
            "agent": agent or self.agent,
            "seed": seed,
            "env_steps": int(entry["env_steps"]),
            "wall_s": float(entry["wall_s"]),
            "sps": float(entry["sps"]),
            "eval_mean": mean,
            "eval_ci95": half,
            "eval_episodes": n,
        }
        row.update({k: float(v) for k, v in entry.items() if k.startswith("training/") and np.size(v) == 1})
        self.rows.append(row)
        if self.path is None:
            return
        writer = self._writers.get((agent, seed))
        if writer is None:
            folder = self._board / agent / f"seed{seed}" if agent else self._board / f"seed{seed}"
            writer = self._writers[agent, seed] = self._writer_type(str(folder))
        for name, value in row.items():
            if name not in ("agent", "seed", "env_steps") and math.isfinite(value):
                writer.add_scalar(name.replace("training/", "train/"), value, row["env_steps"])
        writer.flush()
        self._write_csv()

    def _write_csv(self) -> None:
        extra = sorted({k for row in self.rows for k in row} - set(BASE_COLUMNS))
        temporary = self.path.with_name(f".{self.path.name}.tmp")  # renamed over the old file: never half a file
        with open(temporary, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=[*BASE_COLUMNS, *extra], restval="")
            writer.writeheader()
            writer.writerows(self.rows)
        os.replace(temporary, self.path)

    def close(self) -> None:
        """Closes the event files."""
        for writer in self._writers.values():
            writer.close()
