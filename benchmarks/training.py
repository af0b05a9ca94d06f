"""Training steps/s of `python -m train ppo|sac|apg` on its defaults, each run in a fresh process."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any

ALGORITHMS = ("ppo", "sac", "apg")
QUICK_ARGS = ("--num-timesteps", "20480", "--num-envs", "32", "--num-evals", "2")  # one whole update


def measure(
    algo: str,
    extra_args: tuple[str, ...] = (),
    cache: str | None = None,
    timeout: float = 900.0,
    python: str = sys.executable,
) -> dict[str, Any]:
    """One training run: wall seconds (compile included), steps/s after compilation, paper-test reward.

    `python` runs it. The run compiles from scratch (an empty compilation cache of its own) unless `cache` names
    a folder an earlier run filled. Steps/s after compilation is the env steps between the second and the last
    progress line over the seconds between them: the first line comes before training, the second after the
    training step compiled.
    """
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / algo
        cache_was_filled = cache is not None and any(pathlib.Path(cache).glob("*"))
        cache = cache or str(pathlib.Path(tmp) / "compilation-cache")
        cmd = [python, "-m", "train", algo, "--out", str(out), "--compilation-cache", cache]
        cmd += list(extra_args)
        start = time.perf_counter()
        subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=True)
        command_s = time.perf_counter() - start
        metrics = json.loads((out / "metrics.json").read_text())
        config = json.loads((out / "config.json").read_text())
    history = metrics["progress"][0]
    steady = _steady_rate(history)
    summary = metrics["paper_test"]["linear-deterministic"]["summary"]
    return {
        "algo": algo,
        "args": list(extra_args),
        "warm_cache": cache_was_filled,
        "num_timesteps": config["trainer"]["num_timesteps"],
        "num_envs": config["trainer"]["num_envs"],
        "train_wall_s": metrics["train_wall_s"][0],
        "command_s": command_s,
        "steps_per_s_overall": history[-1]["env_steps"] / metrics["train_wall_s"][0],
        "steps_per_s_after_compile": steady,
        "paper_test": {
            name: summary[name]["mean"] for name in ("total_reward", "settling_time", "steady_state_error", "overshoot")
        },
    }


def _steady_rate(history: list[dict[str, Any]]) -> float | None:
    if len(history) < 3:
        return None
    first, last = history[1], history[-1]
    return (last["env_steps"] - first["env_steps"]) / (last["wall_s"] - first["wall_s"])


def sweep(quick: bool = False, algorithms=None, log=print) -> dict[str, Any]:
    """Every algorithm on its CLI defaults (`--quick`: PPO for a few thousand steps, proving the path works;
    the CLI tests run the others)."""
    algorithms = (("ppo",) if quick else ALGORITHMS) if algorithms is None else algorithms
    rows = []
    with tempfile.TemporaryDirectory() as shared:
        runs = [(algo, None) for algo in algorithms]
        if not quick and "ppo" in algorithms:  # PPO again on the cache its first run filled: a rerun's time
            runs = [("ppo", shared), ("ppo", shared)] + [run for run in runs if run[0] != "ppo"]
        for algo, cache in runs:
            rows.append(measure(algo, QUICK_ARGS if quick else (), cache=cache))
            _log_row(rows[-1], log)
    return {"rows": rows}


def _log_row(row: dict[str, Any], log) -> None:
    algo = row["algo"] + (" (warm compilation cache)" if row["warm_cache"] else "")
    steady = row["steps_per_s_after_compile"]
    log(
        f"train {algo}: {row['num_timesteps']:,d} steps in {row['train_wall_s']:.1f} s "
        f"({row['steps_per_s_overall']:,.0f} steps/s overall"
        + (f", {steady:,.0f} after compile" if steady else "")
        + f"), paper test {row['paper_test']['total_reward']:.3f}"
    )
