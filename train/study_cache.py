"""The study's cached batteries: computed once into JSON, read back only in the structure the study writes."""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from quadsim_jax import evaluation, scenarios
from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.evaluation.metrics import METRICS
from train import study_stats
from train.cli import UsageError, read_json, write_json

if TYPE_CHECKING:
    from train.study_plan import Battery
    from train.study_settings import StudySettings

EVALUATION_SETTINGS = ("episodes", "eval_seed")  # what the cached batteries depend on


def check_settings(settings: StudySettings, configs: Mapping[str, RunConfig], out: pathlib.Path) -> None:
    """Refuses a resume into `out` under other training configs or battery settings; records the latter."""
    for algo, config in configs.items():
        folder = out / algo
        if (folder / "config.json").is_file() and read_json(folder / "config.json") != config.to_dict():
            raise UsageError(
                f"--out holds a {algo} training of another config ({folder / 'config.json'}); resume the study with "
                "the settings it was started with, or give a new --out"
            )
    path = out / "evaluation_settings.json"
    recorded = {name: getattr(settings, name) for name in EVALUATION_SETTINGS}
    if path.is_file() and read_json(path) != recorded:
        raise UsageError(
            f"--out holds a study evaluated with {read_json(path)}, not {recorded}; resume it with "
            "those settings, or give a new --out"
        )
    write_json(path, recorded, indent=None)


def battery(
    name: str,
    agent: Callable | list[str],
    settings: StudySettings,
    folder: pathlib.Path,
    episodes: Battery,
    structured: bool = False,
) -> dict[str, Any]:
    """A classical controller's or a learned agent's seeds' paper's test and robust battery, cached in `folder`."""
    path = folder / f"{name}.json"
    if path.is_file():
        needed = {*METRICS, *map(study_stats.table3_key, METRICS)}
        return cached_battery(path, episodes.names, needed, settings.episodes)
    key = jax.random.PRNGKey(settings.eval_seed)
    where = {"variants": episodes.variants, "env_kwargs": episodes.env_kwargs}
    if isinstance(agent, list):
        policy_of, params = checkpoint.load_population(agent)
        paper = evaluation.evaluate_population(policy_of, params, key, timing_repeats=1, **where)
        robust = evaluation.evaluate_robust_population(policy_of, params, key, settings.episodes, **where)
        members = list(zip(evaluation.members(paper), evaluation.members(robust)))
    else:
        design = lambda env: agent(scenarios.nominal_design(env, structured))  # noqa: E731
        members = [
            (
                evaluation.evaluate(design, key, timing_repeats=1, **where),
                evaluation.evaluate_robust(design, key, settings.episodes, **where),
            )
        ]
    named = dict(zip(episodes.variants, episodes.names))
    lead = episodes.variants[episodes.names.index(episodes.headline)]
    result = {
        "paper": [
            {named[v]: {k: np.asarray(x).tolist() for k, x in r.metrics.items()} for v, r in p.items()}
            for p, _ in members
        ],
        "robust": [
            {named[v]: np.asarray(r.metrics["total_reward"]).tolist() for v, r in b.items()} for _, b in members
        ],
        "responses": [np.asarray(p[lead].trajectory.x).tolist() for p, _ in members],
        "time": np.asarray(members[0][0][lead].trajectory.time).tolist(),
    }
    folder.mkdir(parents=True, exist_ok=True)
    write_json(path, result, indent=None)
    return result


def cached_battery(path: pathlib.Path, names: Sequence[str], metrics: Collection[str], episodes: int) -> dict[str, Any]:
    """The battery at `path` if it holds `metrics` and `episodes` rewards of each of `names`; else UsageError."""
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
