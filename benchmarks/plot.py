"""The throughput plot: env steps/s against batch size, one line per variant, the paper-style peer marked."""

from __future__ import annotations

import pathlib
from typing import Any

from matplotlib.figure import Figure

from quadsim_jax import variants


def plot_throughput(results: dict[str, Any], path: pathlib.Path) -> pathlib.Path:
    """Writes a log-log plot of steps/s against batch size to `path`."""
    fig = Figure(figsize=(7, 4.5), layout="tight")
    ax = fig.subplots()
    rows = [r for r in results["throughput"]["rows"] if r["shared_params"] and not r["autoreset"]]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["batch"])
        ax.plot(
            [r["batch"] for r in mine], [r["steps_per_s"] for r in mine], marker="o", label=variants.get(variant).title
        )
    if "paper_baseline" in results:
        ax.axhline(results["paper_baseline"]["steps_per_s"], color="k", ls="--", label="paper-style numpy/scipy, 1 env")
    if "paper_baseline_lean" in results:
        ax.axhline(results["paper_baseline_lean"]["steps_per_s"], color="k", ls=":", label="same, scalar field")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("parallel envs (batch)")
    ax.set_ylabel("env steps / s")
    ax.set_title(f"quadsim-jax throughput, {results['machine']['cpu']} x{results['machine']['cpu_count']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    return path
