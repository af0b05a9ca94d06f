"""The study's entries from its batteries: per agent its tests with intervals and its paired comparisons."""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim_jax.evaluation import statistics
from quadsim_jax.evaluation.metrics import BOUNDS, METRICS, SIGNAL_METRICS


def table3_key(metric: str) -> str:
    """The per-episode metric the paper's Table 3 reports as `metric`: a signal metric on phi."""
    return f"{metric}_phi" if metric in SIGNAL_METRICS else metric


def _summary(values, metric: str) -> dict:
    """`statistics.summary` of a metric's values, its intervals within the metric's range."""
    return statistics.summary(values, bounds=BOUNDS[metric])


def agent_summary(
    kind: str, runs: dict[str, Any], baseline: dict[str, Any], train_seconds: float | None, episodes
) -> dict:
    """One agent's entry of study.json from its per-seed (or single) batteries and LQR's."""
    paper = {m: _summary([p[episodes.headline][m] for p in runs["paper"]], m) for m in METRICS}
    by_variant = {v: {m: _summary([p[v][m] for p in runs["paper"]], m) for m in METRICS} for v in episodes.names}
    per_seed = _robust(runs, episodes)
    over = [np.mean(s) for s in per_seed] if kind == "learned" else per_seed[0]  # the unit of the interval
    against = paired(kind, runs, baseline, episodes)
    return {
        "kind": kind,
        "variant": episodes.headline,
        "table3_variant": episodes.table3,
        "paper_test": paper,
        "paper_test_by_variant": by_variant,
        "table3": {m: _summary([p[episodes.table3][table3_key(m)] for p in runs["paper"]], m) for m in METRICS},
        "robust": {
            "episodes": int(per_seed[0].size),
            "total_reward": _interval(over, BOUNDS["total_reward"]),
            "difference_to_lqr": against["difference"],
            "p_beats_lqr": against["p_beats"],
            "p_beats_lqr_ci95": against["p_beats_ci95"],
        },
        "train_seconds": train_seconds,
    }


def scenario_agents(
    learned: dict[str, Any],
    classical: dict[str, Any],
    seconds: dict[str, float],
    policies: dict[str, str],
    controllers: list[str],
    baseline: str,
    episodes,
) -> dict[str, Any]:
    """One scenario's agents of study.json: the learned ones, each against the best of `controllers` too, then those."""
    agents = {
        algo: {**agent_summary("learned", run, classical[baseline], seconds[algo], episodes), "policy": policies[algo]}
        for algo, run in learned.items()
    }
    for name in controllers:
        agents[name] = agent_summary("classical", classical[name], classical[baseline], None, episodes)
    if controllers:  # the question of a scenario: does a learned agent beat every classical controller?
        best = max(controllers, key=lambda n: agents[n]["robust"]["total_reward"]["mean"])
        for algo, run in learned.items():
            agents[algo]["robust"]["versus_best_classical"] = {
                "agent": best,
                **paired("learned", run, classical[best], episodes),
            }
    return agents


def _robust(runs: dict[str, Any], episodes) -> list[np.ndarray]:
    """Per seed (one for a classical controller), the robust battery's total rewards over `episodes`' names."""
    return [np.concatenate([r[v] for v in episodes.names]) for r in runs["robust"]]


def paired(kind: str, runs: dict[str, Any], baseline: dict[str, Any], episodes) -> dict[str, Any]:
    """An agent against a baseline on the paired battery: the reward difference's CI and P(beats it) with its CI."""
    per_seed, (base,) = _robust(runs, episodes), _robust(baseline, episodes)
    gaps = [np.mean(s - base) for s in per_seed] if kind == "learned" else per_seed[0] - base
    pairs = np.concatenate(per_seed), np.tile(base, len(per_seed))
    return {
        "difference": _interval(gaps),
        "p_beats": statistics.probability_of_improvement(*pairs),
        "p_beats_ci95": list(statistics.paired_bootstrap_ci(*pairs)),
    }


def _interval(values, bounds: tuple[float, float] = (-np.inf, np.inf)) -> dict[str, Any]:
    """`{"mean", "ci95"}`: the mean and Student-t 95 % CI of `values`, the interval within `bounds`."""
    mean, low, high = statistics.mean_ci(values)
    return {"mean": mean, "ci95": [float(np.clip(low, *bounds)), float(np.clip(high, *bounds))]}
