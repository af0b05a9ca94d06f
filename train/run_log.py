"""The record of a training run: its progress lines, `training_log.csv` and TensorBoard events."""

from __future__ import annotations

import csv
import math
import pathlib
import time
from typing import Any

import numpy as np

from quadsim_jax import files
from quadsim_jax.evaluation import statistics

BASE_COLUMNS = ("agent", "seed", "env_steps", "wall_s", "sps", "eval_mean", "eval_ci95", "eval_episodes")


def eval_summary(rewards: Any) -> tuple[float, float, int]:
    """Mean, Student-t 95 % CI half-width and count of one evaluation's (finite) episode rewards."""
    mean, low, high = statistics.mean_ci(rewards)
    return mean, (high - low) / 2, int(np.isfinite(np.asarray(rewards, np.float64)).sum())


class RunLog:
    """Appends progress reports to `out`'s `training_log.csv` and `tensorboard/`; with `out=None` keeps the rows."""

    def __init__(self, out: pathlib.Path | None, agent: str = ""):
        self.agent = agent
        self.rows: list[dict[str, Any]] = []
        self._writers: dict[tuple[str, int], Any] = {}
        self.path = None if out is None else out / "training_log.csv"
        if out is not None:
            self._board = out / "tensorboard"

    def add(self, seed: int, entry: dict[str, Any], agent: str = "") -> None:
        """Records one seed's progress entry; `agent` names the agent where one run folder trains several."""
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
            from tensorboardX import SummaryWriter  # where torch is installed it imports torch: only once it logs

            folder = self._board / agent / f"seed{seed}" if agent else self._board / f"seed{seed}"
            writer = self._writers[agent, seed] = SummaryWriter(str(folder))
        for name, value in row.items():
            if name not in ("agent", "seed", "env_steps") and math.isfinite(value):
                writer.add_scalar(name.replace("training/", "train/"), value, row["env_steps"])
        writer.flush()
        self._write_csv()

    def _write_csv(self) -> None:
        extra = sorted({k for row in self.rows for k in row} - set(BASE_COLUMNS))
        with files.atomic_path(self.path) as temporary, open(temporary, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=[*BASE_COLUMNS, *extra], restval="")
            writer.writeheader()
            writer.writerows(self.rows)

    def close(self) -> None:
        """Closes the event files."""
        for writer in self._writers.values():
            writer.close()


class Progress:
    """Prints one line per evaluation: env steps of the planned total, steps/s, eval reward, elapsed, ETA."""

    def __init__(
        self, algo: str, seeds: list[int], total_steps: int, log: RunLog, eval_episodes: int, replayed: int = 0
    ):
        self.algo, self.seeds, self.total, self.log, self.replayed = algo, seeds, total_steps, log, replayed
        self.resumed_steps = 0
        self.eval_episodes = eval_episodes
        self.label = f"{seeds[0]}..{seeds[-1]}" if consecutive(seeds) and len(seeds) > 2 else ",".join(map(str, seeds))
        self.start = time.perf_counter()
        self.first: float | None = None
        self.history: list[dict[str, Any]] = []
        self.seed_histories: list[list[dict[str, Any]]] = [[] for _ in seeds]

    def entry(self, entry: dict[str, Any]) -> None:
        """Records and prints one history entry (values per seed); of a resume's replayed entries it says the last."""
        self.history.append(entry)
        for i, seed in enumerate(self.seeds):
            self.seed_histories[i].append(_seed_entry(entry, i))
            self.log.add(seed, self.seed_histories[i][-1])
        if len(self.history) < self.replayed:
            return
        if len(self.history) == self.replayed:
            reward = float(np.mean(entry["eval_rewards"]))
            print(
                f"  [{self.algo} seed {self.label}] resumed from the snapshot at {entry['env_steps']:,d} steps "
                f"(validation reward {reward:.3f})",
                flush=True,
            )
            self.first = time.perf_counter() - self.start
            self.resumed_steps = entry["env_steps"]
            return
        self._print(entry["env_steps"], float(np.mean(entry["eval_rewards"])), entry["sps"])

    def _print(self, steps: int, reward: float, sps: float) -> None:
        now = time.perf_counter() - self.start
        tag = f"  [{self.algo} seed {self.label}]"
        if self.first is None:
            self.first = now
            print(
                f"{tag} initial validation reward {reward:.3f} after {now:.1f} s; compiling the training step...",
                flush=True,
            )
            return
        steps = min(steps, self.total)
        rate = (steps - self.resumed_steps) / max(now - self.first, 1e-9)
        left = (self.total - steps) / rate if rate > 0 else math.nan
        print(
            f"{tag} {steps:>10,d}/{self.total:,d} steps  {sps:>8,.0f} steps/s  validation reward {reward:8.3f}  "
            f"elapsed {now:5.1f} s  ETA {left:4.0f} s",
            flush=True,
        )


def consecutive(seeds: list[int]) -> bool:
    """Whether `seeds` are `first, first + 1, ...`."""
    return seeds == list(range(seeds[0], seeds[0] + len(seeds)))


def _seed_entry(entry: dict[str, Any], i: int) -> dict[str, Any]:
    """Seed `i`'s view of a multi-seed history entry, with its evaluation summarised."""
    out = {k: v[i] if isinstance(v, list) else v for k, v in entry.items()}
    out["eval_mean"], out["eval_ci95"], out["eval_episodes"] = eval_summary(out.pop("eval_rewards"))
    return out
