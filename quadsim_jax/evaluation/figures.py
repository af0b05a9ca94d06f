"""Figures of evaluated episodes, drawn on `matplotlib.figure.Figure` objects (no pyplot, no backend switch)."""

from __future__ import annotations

import os

import jax
import numpy as np
from matplotlib.figure import Figure

from quadsim_jax import variants as variants_lib
from quadsim_jax.rollout import Trajectory

STATE_LABELS = ("phi", "phidot", "theta", "thetadot", "psi", "psidot")
STATE_UNITS = ("rad", "rad/s", "rad", "rad/s", "rad", "rad/s")


def save(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> str:
    """Writes `fig` to `path` (folders created) and returns the path."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def response_figure(trajectories: dict[str, dict[str, Trajectory]], axis: int = 0, episode: int = 0) -> Figure:
    """Figure 2: state `axis` and its rate against time, one row per variant, one line per policy."""
    if axis % 2:
        raise ValueError(f"axis must be an angle entry (0, 2 or 4); got {axis}")
    variants = list(dict.fromkeys(v for per_policy in trajectories.values() for v in per_policy))
    fig = Figure(figsize=(11, 2.6 * len(variants)), layout="tight")
    axes = fig.subplots(len(variants), 2, squeeze=False, sharex=True)
    for row, variant in enumerate(variants):
        reference_drawn = False
        for policy, per_variant in trajectories.items():
            if variant not in per_variant:
                continue
            traj = jax.tree.map(np.asarray, per_variant[variant])
            if traj.x.ndim == 3:
                traj = jax.tree.map(lambda a: a[episode], traj)
            for col, entry in enumerate((axis, axis + 1)):
                axes[row, col].plot(traj.time, traj.x[:, entry], label=policy, lw=1.2)
                if not reference_drawn:
                    axes[row, col].plot(traj.time, traj.reference[:, entry], "k--", lw=0.8, label="reference")
            reference_drawn = True
        title = variants_lib.get(variant).title
        for col, entry in enumerate((axis, axis + 1)):
            axes[row, col].set_title(f"{title}: {STATE_LABELS[entry]}", fontsize=9)
            axes[row, col].set_ylabel(f"{STATE_LABELS[entry]} ({STATE_UNITS[entry]})")
            axes[row, col].grid(alpha=0.3)
    for col in range(2):
        axes[-1, col].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    return fig


def plot_responses(trajectories: dict[str, dict[str, Trajectory]], path: str, axis: int = 0, episode: int = 0) -> str:
    """`response_figure` written to `path`."""
    return save(response_figure(trajectories, axis, episode), path)


def training_curve_figure(histories: list[list[dict]], labels: list[str], title: str) -> Figure:
    """Eval reward against env steps, one line per run."""
    fig = Figure(figsize=(6, 3.5), layout="tight")
    ax = fig.subplots()
    for label, history in zip(labels, histories):
        ax.plot([h["env_steps"] for h in history], [h["eval_reward"] for h in history], marker="o", label=label)
    ax.set_xlabel("env steps")
    ax.set_ylabel("total reward, paper's test")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return fig
