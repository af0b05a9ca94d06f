"""Summaries of per-episode metrics (mean and Student-t 95 % CI) and the Table-3-like markdown and CSV."""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from quadsim_jax import metrics as metrics_lib
from quadsim_jax import variants as variants_lib

FLAGS = ("rose", "settled", "terminated")


def summarize(values: dict[str, np.ndarray]) -> dict[str, tuple[float, float, int]]:
    """Mean, Student-t 95 % CI half-width (NaN for one sample) and count per metric; flags become fractions."""
    from scipy import stats

    out = {}
    for name, array in values.items():
        sample = np.asarray(array, dtype=np.float64).reshape(-1)
        sample = sample[np.isfinite(sample)]
        label = f"{name}_fraction" if name in FLAGS else name
        n = sample.size
        if n == 0:
            out[label] = (math.nan, math.nan, 0)
            continue
        mean = float(np.mean(sample))
        if n > 1:
            half = float(stats.t.ppf(0.975, n - 1) * np.std(sample, ddof=1) / math.sqrt(n))
        else:
            half = math.nan
        out[label] = (mean, half, n)
    return out


def _cell(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "n/a"
    text = f"{mean:.4g}"
    return text if math.isnan(half) else f"{text} ± {half:.2g}"


def write_tables(results: dict[str, dict], out_dir: str, stem: str = "comparison") -> tuple[str, str]:
    """Writes `results[policy][variant]` as a markdown table per variant and one long-format CSV."""
    os.makedirs(out_dir, exist_ok=True)
    policies = list(results)
    variants = list(dict.fromkeys(v for per_policy in results.values() for v in per_policy))
    rows = list(metrics_lib.METRICS) + [f"{f}_fraction" for f in FLAGS]
    lines = []
    for variant in variants:
        lines += [f"## {variants_lib.get(variant).title}", "", "| metric | " + " | ".join(policies) + " |"]
        lines.append("|---|" + "---|" * len(policies))
        for row in rows:
            unit = metrics_lib.UNITS.get(row, "")
            label = f"{row.replace('_', ' ')} ({unit})" if unit else row.replace("_", " ")
            cells = []
            for policy in policies:
                result = results[policy].get(variant)
                cells.append(_cell(*result.summary.get(row, (math.nan, math.nan, 0))[:2]) if result else "n/a")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    md_path = os.path.join(out_dir, f"{stem}.md")
    with open(md_path, "w") as f:
        f.write("\n".join(lines))
    csv_path = os.path.join(out_dir, f"{stem}.csv")
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", "policy", "metric", "mean", "ci95", "n"])
        for variant in variants:
            for policy in policies:
                result = results[policy].get(variant)
                if result is None:
                    continue
                for row in rows:
                    mean, half, n = result.summary.get(row, (math.nan, math.nan, 0))
                    writer.writerow([variant, policy, row, f"{mean:.6g}", f"{half:.6g}", n])
    return md_path, csv_path
