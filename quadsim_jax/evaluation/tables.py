"""Summaries of per-episode metrics (mean and Student-t 95 % CI) and the Table-3-like markdown and CSV."""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from quadsim_jax import files
from quadsim_jax import variants as variants_lib
from quadsim_jax.evaluation import metrics as metrics_lib
from quadsim_jax.evaluation import statistics

FLAGS = ("rose", "settled", "terminated")
AXIS_SYMBOLS = {"phi": "φ (roll)", "theta": "θ (pitch)", "psi": "ψ (yaw)"}
SIGNAL_ROWS = frozenset(
    [*metrics_lib.SIGNAL_METRICS, *(f"{m}_{a}" for m in metrics_lib.SIGNAL_METRICS for a in metrics_lib.AXES)]
)

DEFINITIONS = (
    "Angles in rad, rates in rad/s, times in s, overshoot in % of the step; reward is dimensionless. "
    "Each signal metric is measured on phi, theta and psi separately from the step `S = r - y0` (wrapped); "
    "the first rows are the mean over the three axes, the rows named by an axis follow.",
    "",
    "- **rise time**: time from 10 % to 90 % of the step (first crossings, interpolated between samples); "
    "the record's duration where the response never got there.",
    "- **settling time**: time after which the response stays within ±2 % of the step around the reference to "
    "the end (the last entry into the band); the duration where it is outside the band at the end.",
    "- **overshoot**: how far the response goes past the reference, in % of the step (0 if it never does).",
    "- **peak time**: time of the response's first maximum along the step.",
    "- **steady-state error**: |mean tracking error| over the last 10 % of the episode, in rad.",
    "- **total reward**: sum of the env's rewards over the episode (up to a termination).",
    "- **computation time**: wall time of one compiled episode rollout (compilation excluded), in s.",
    "- **rose / settled fraction**: share of episodes whose three axes all reached 90 % of the step / settled "
    "(per axis in the axis rows).",
    "- **terminated fraction**: share of episodes that ended early because a rate left its soft limit (or the "
    "state went non-finite): they diverged. Their signal metrics are left out of the means; a cell whose "
    "episodes all diverged reads `diverged`.",
    "",
    "Cells read mean ± 95 % CI half-width (Student t) over the episodes; n/a where nothing was measured.",
)


def _is_flag(name: str) -> bool:
    return name in FLAGS or name.rsplit("_", 1)[0] in FLAGS


def summarize(values: dict[str, np.ndarray]) -> dict[str, tuple[float, float, int]]:
    """Mean, Student-t 95 % CI half-width (NaN for one sample) and count per metric; flags become fractions."""
    out = {}
    for name, array in values.items():
        mean, low, high = statistics.mean_ci(array)
        label = f"{name}_fraction" if _is_flag(name) else name
        out[label] = (mean, (high - low) / 2, int(np.isfinite(np.asarray(array, np.float64)).sum()))
    return out


def table_rows() -> list[str]:
    """Summary keys in table order: 3-axis means, flag fractions, then each axis's metrics and flags."""
    rows = list(metrics_lib.METRICS) + [f"{f}_fraction" for f in FLAGS]
    for axis in metrics_lib.AXES:
        rows += [f"{m}_{axis}" for m in metrics_lib.SIGNAL_METRICS]
        rows += [f"{f}_{axis}_fraction" for f in metrics_lib.SIGNAL_FLAGS]
    return rows


def _label(row: str) -> str:
    parts = row.split("_")
    axis = next((a for a in metrics_lib.AXES if a in parts), None)
    base = "_".join(p for p in parts if p != axis)
    unit = metrics_lib.UNITS.get(base, "")
    text = base.replace("_", " ") if axis is None else f"{AXIS_SYMBOLS[axis]}: {base.replace('_', ' ')}"
    return f"{text} ({unit})" if unit else text


def _cell(summary: dict, row: str) -> str:
    mean, half, _ = summary.get(row, (math.nan, math.nan, 0))
    if math.isnan(mean):
        diverged = summary.get("terminated_fraction", (0.0,))[0] == 1.0
        return "diverged" if diverged and row in SIGNAL_ROWS else "n/a"
    text = f"{mean:.4g}"
    return text if math.isnan(half) else f"{text} ± {half:.2g}"


def describe(results: dict[str, dict]) -> str:
    """Which test `results[policy][variant]` come from, read off its trajectories."""
    trajectories = [r.trajectory for per in results.values() for r in per.values() if r is not None]
    if not trajectories:
        return "No results."
    traj = trajectories[0]
    time = np.asarray(traj.time).reshape(-1, np.shape(traj.time)[-1])[0]
    duration = float(time[-1] - time[0])
    if np.ndim(traj.x) == 3:
        return (
            f"The robust battery: {np.shape(traj.x)[0]} episodes per variant, each with a random reference, a random "
            f"initial attitude and its own noise seed; {duration:.3g} s per episode."
        )
    shortened = "" if math.isclose(duration, 5.0) else " (the paper's is 5 s)"
    return (
        "The paper's step test (Table 3): x0 = [pi/4, 0, 0, 0, 0, 0], reference [1, 0, 1, 0, 1, 0], "
        f"{duration:.3g} s{shortened}, one episode per variant."
    )


def markdown(results: dict[str, dict], title: str = "Step-response metrics", description: str | None = None) -> str:
    """The markdown text of `write_tables`: header, definitions, then a table per variant."""
    policies = list(results)
    variants = list(dict.fromkeys(v for per_policy in results.values() for v in per_policy))
    lines = [f"# {title}", "", describe(results) if description is None else description, "", *DEFINITIONS, ""]
    for variant in variants:
        lines += [f"## {variants_lib.get(variant).title}", "", "| metric | " + " | ".join(policies) + " |"]
        lines.append("|---|" + "---|" * len(policies))
        for row in table_rows():
            cells = []
            for policy in policies:
                result = results[policy].get(variant)
                cells.append(_cell(result.summary, row) if result else "n/a")
            lines.append(f"| {_label(row)} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_tables(
    results: dict[str, dict],
    out_dir: str,
    stem: str = "comparison",
    title: str = "Step-response metrics",
    description: str | None = None,
) -> tuple[str, str]:
    """Writes `results[policy][variant]` as markdown (header, one table per variant) and one long-format CSV,
    each whole or not at all.

    `description` says which test the results come from; by default it is read off the trajectories.
    """
    md_path = os.path.join(out_dir, f"{stem}.md")
    files.write_text(md_path, markdown(results, title, description))
    csv_path = os.path.join(out_dir, f"{stem}.csv")
    with files.atomic_path(csv_path) as temporary, open(temporary, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", "policy", "metric", "mean", "ci95", "n"])
        for variant in dict.fromkeys(v for per_policy in results.values() for v in per_policy):
            for policy, per_variant in results.items():
                result = per_variant.get(variant)
                if result is None:
                    continue
                keys = list(dict.fromkeys([*table_rows(), *result.summary]))
                for row in keys:
                    mean, half, n = result.summary.get(row, (math.nan, math.nan, 0))
                    writer.writerow([variant, policy, row, f"{mean:.6g}", f"{half:.6g}", n])
    return md_path, csv_path
