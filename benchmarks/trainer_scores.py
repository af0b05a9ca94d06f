"""How the trainer benchmarks score a trainer over seeds: the paper's test beside LQR, mean, 95 % CI and worst seed."""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim_jax.controllers import classical
from quadsim_jax.evaluation import paper
from quadsim_jax.evaluation.statistics import mean_ci

VARIANT = "nonlinear-deterministic"  # the paper's test every trainer is scored on


def lqr_reward() -> float:
    """LQR's total reward on the paper's test."""
    return float(paper.evaluate(classical.lqr, variants=(VARIANT,), timing_repeats=1)[VARIANT].metrics["total_reward"])


def summary(rewards: np.ndarray, env_steps: int, seconds: float) -> dict[str, Any]:
    """One trainer's record: per-seed rewards, mean, 95 % t CI, worst, training seconds and env steps per second."""
    rewards = np.asarray(rewards)
    mean, low, high = mean_ci(rewards)
    return {
        "env_steps": env_steps,
        "rewards": rewards.tolist(),
        "mean": mean,
        "ci95": [low, high],
        "worst": float(rewards.min()),
        "train_s": seconds,
        "env_steps_per_s": env_steps * rewards.size / seconds,
    }


def summary_line(name: str, record: dict[str, Any], lqr: float) -> str:
    """`record` (from `summary`) in one line."""
    (low, high), seeds = record["ci95"], len(record["rewards"])
    return (
        f"{name}: {record['mean']:.3f} [{low:.3f}, {high:.3f}] (worst {record['worst']:.3f}) over {seeds} seeds, "
        f"{record['env_steps']} steps each in {record['train_s']:.1f} s ({record['env_steps_per_s']:.0f} env "
        f"steps/s); LQR {lqr:.3f}"
    )
