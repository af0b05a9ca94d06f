"""The study's cached results, read back only when they have the structure the study writes: a damaged or foreign
file is refused in one line naming it, never a `KeyError` halfway through the report."""

from __future__ import annotations

import pathlib
from collections.abc import Collection, Sequence
from typing import Any

from train.cli import UsageError, read_json


def battery(path: pathlib.Path, names: Sequence[str], metrics: Collection[str], episodes: int) -> dict[str, Any]:
    """The cached battery at `path`: per member the paper's test (`metrics` of each of `names`) and `episodes`
    robust total rewards of each of `names`, its responses and their time; UsageError for any other structure."""
    result = read_json(path)
    return _checked(path, result, _battery_problem(result, set(names), set(metrics), episodes))


def training_metrics(path: pathlib.Path) -> dict[str, Any]:
    """A finished training's `metrics.json` at `path`, with the training times and checkpoints the study reuses."""
    metrics = read_json(path)
    return _checked(path, metrics, _metrics_problem(metrics))


def _checked(path: pathlib.Path, value: Any, problem: str | None) -> Any:
    if problem is not None:
        raise UsageError(f"{path} is not what the study writes ({problem}); delete it to recompute it")
    return value


def _battery_problem(result: Any, names: set[str], metrics: set[str], episodes: int) -> str | None:
    keys = ("paper", "robust", "responses", "time")
    if not isinstance(result, dict) or any(key not in result for key in keys):
        return f"a JSON object of {', '.join(keys)} expected"
    paper, robust = result["paper"], result["robust"]
    if not (isinstance(paper, list) and isinstance(robust, list) and paper and len(paper) == len(robust)):
        return "paper and robust must be lists of one entry per member"
    if not (isinstance(result["responses"], list) and len(result["responses"]) == len(paper)):
        return "responses must be a list of one response per member"
    listed = ", ".join(sorted(names))
    for entry in paper:
        if not isinstance(entry, dict) or set(entry) != names:
            return f"each paper entry must map {listed} to metrics"
        if any(not isinstance(entry[n], dict) or not metrics <= set(entry[n]) for n in names):
            return "a paper entry lacks metrics"
    for entry in robust:
        if not isinstance(entry, dict) or set(entry) != names:
            return f"each robust entry must map {listed} to total rewards"
        if any(not isinstance(entry[n], list) or len(entry[n]) != episodes for n in names):
            return f"each robust entry must hold {episodes} total rewards per variant"
    return None


def _metrics_problem(metrics: Any) -> str | None:
    if not isinstance(metrics, dict):
        return "a JSON object expected"
    walls, paths = metrics.get("train_wall_s"), metrics.get("checkpoints")
    if not (isinstance(walls, list) and walls and all(isinstance(w, (int, float)) for w in walls)):
        return "train_wall_s must be a list of seconds"
    if not (isinstance(paths, list) and paths and all(isinstance(p, str) for p in paths)):
        return "checkpoints must be a list of folders"
    best = metrics.get("best_checkpoints") or []
    if not (isinstance(best, list) and all(isinstance(p, str) for p in best)):
        return "best_checkpoints must be a list of folders"
    return None
