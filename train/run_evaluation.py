"""What a training run reports after it trains: its checkpoints' paper's and robust tests, tables and figures."""

from __future__ import annotations

import concurrent.futures
import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from quadsim_jax import evaluation, render
from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.evaluation import figures

VALIDATION_CURVE_LABEL = "validation reward\n(mean of {episodes} episodes)"  # the training curve's y-axis


def compile_paper_test(config: RunConfig, seeds: int) -> concurrent.futures.Future:
    """A future of the `policy_of` whose paper's test compiles in a thread while `seeds` seeds of `config` train."""

    def compile_test():
        policy_of, params = checkpoint.population_like(config, 2 * seeds)
        evaluation.evaluate_population(policy_of, params, timing_repeats=1)
        return policy_of

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="paper-test")
    future = pool.submit(compile_test)
    pool.shutdown(wait=False)  # the thread ends with its task
    return future


def paper_test(
    config: RunConfig,
    folders: dict[str, list[str]],
    out: pathlib.Path,
    compiled: concurrent.futures.Future | None = None,
) -> tuple[dict[str, Any], dict[str, float]]:
    """The paper's test of the checkpoints `folders` in `out`, tables and figures: metrics.json's entries, timings."""
    algo, seeds = config.algo, config.run.seed_list
    clock = time.perf_counter()
    paths = {kind: [out / folder for folder in folders[kind]] for kind in folders}
    policy_of = compiled.result() if compiled is not None else None
    results = evaluate_checkpoints(algo, paths, config.run.eval_episodes, out, policy_of)
    phases = {"paper_test": time.perf_counter() - clock}
    entries = {"paper_test": summaries(results["final"]["paper"])}
    if "best" in results:
        entries["paper_test_best"] = summaries(results["best"]["paper"])
    if "robust" in results["final"]:
        entries["robust_test"] = summaries(results["final"]["robust"])
    clock = time.perf_counter()
    write_figures(algo, seeds, results["final"]["paper"], results["final"]["per_seed"], out)
    phases["figures"] = time.perf_counter() - clock
    return entries, phases


def write_training_curve(algo, seeds, runs, episodes: int, out: pathlib.Path) -> None:
    """The validation reward of every seed over training."""
    labels = [f"seed {seed}" for seed in seeds]
    ylabel = VALIDATION_CURVE_LABEL.format(episodes=episodes)
    curve = evaluation.training_curve_figure([run.history for run in runs], labels, f"{algo.upper()} training", ylabel)
    figures.save(curve, out / "training_curve.png")


def write_figures(algo, seeds, paper, per_seed, out: pathlib.Path) -> None:
    """The final policies' attitude GIF (encoded in a thread), three-axis step response and Figure 2."""
    variant = "nonlinear-deterministic"
    caption = f"{algo.upper()} seed {seeds[0]} (final), paper's test, {variant}"
    frames, fps = evaluation.attitude_frames(paper[variant].trajectory, caption=caption)
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="gif") as pool:
        gif = pool.submit(render.save_gif, frames, out / "attitude.gif", fps)
        title = f"{algo.upper()} (final), the paper's step test, {variant}"
        responses = {f"{algo.upper()} seed {seed}": r[variant].trajectory for seed, r in zip(seeds, per_seed)}
        figures.save(evaluation.step_response_figure(responses, title), out / "step_response.png")
        per_variant = {
            f"{algo.upper()} seed {seed}": {v: r[v].trajectory for v in r} for seed, r in zip(seeds, per_seed)
        }
        evaluation.plot_responses(per_variant, str(out / "figure2.png"))
        gif.result()


def evaluate_checkpoints(
    algo: str, folders: dict[str, list], eval_episodes: int, out: pathlib.Path, policy_of: Callable | None = None
):
    """The paper's test of each kind's checkpoints in one program per variant, the final ones' robust test, tables."""
    kinds = [kind for kind in folders if folders[kind]]
    count = {kind: len(folders[kind]) for kind in kinds}
    seeds = max(count.values())
    print(
        f"evaluating the {' and '.join(kinds)} policies of {seeds} seed(s) on the paper's test, 4 variants...",
        flush=True,
    )
    loaded_policy_of, params = checkpoint.load_population([path for kind in kinds for path in folders[kind]])
    policy_of = loaded_policy_of if policy_of is None else policy_of
    members = evaluation.members(evaluation.evaluate_population(policy_of, params))
    label = {kind: f"{algo.upper()} {kind}" + (f" ({n} seeds)" if n > 1 else "") for kind, n in count.items()}
    results = {}
    for kind in kinds:
        per_seed, members = members[: count[kind]], members[count[kind] :]
        paper = {variant: _combine([r[variant] for r in per_seed]) for variant in per_seed[0]}
        md_path, _ = evaluation.write_tables({label[kind]: paper}, str(out), stem=_stem(kind))
        if kind == "final":
            print_summary(label[kind], paper, md_path)
        results[kind] = {"paper": paper, "per_seed": per_seed}
    if eval_episodes and "final" in results:
        final = jax.tree.map(lambda leaf: leaf[: count["final"]], params)
        robust = evaluation.members(evaluation.evaluate_robust_population(policy_of, final, num_episodes=eval_episodes))
        results["final"]["robust"] = {variant: _combine([r[variant] for r in robust]) for variant in robust[0]}
        evaluation.write_tables({label["final"]: results["final"]["robust"]}, str(out), stem="metrics_robust")
    return results


def _stem(kind: str) -> str:
    return "metrics" if kind == "final" else f"metrics_{kind}"


def print_summary(label: str, paper: dict[str, Any], md_path: str) -> None:
    """The paper's test in a few lines: the total reward, settling and overshoot of each variant."""
    print(f"{label} on the paper's test (mean +- 95 % CI half-width; every metric and axis: {md_path}):")
    for variant, result in paper.items():
        cells = []
        for name, unit in (("total_reward", ""), ("settling_time", " s"), ("overshoot", " %")):
            mean, half, _ = result.summary[name]
            interval = f" +- {half:.3g}" if math.isfinite(half) else ""
            cells.append(f"{name.replace('_', ' ')} {mean:.4g}{interval}{unit}")
        print(f"  {variant:<24} " + ", ".join(cells), flush=True)


def _combine(results: list) -> Any:
    """One EvalResult whose metrics stack the seeds' (one value per seed and episode)."""
    if len(results) == 1:
        return results[0]
    values = {k: np.concatenate([np.reshape(r.metrics[k], -1) for r in results]) for k in results[0].metrics}
    return results[0]._replace(metrics=values, summary=evaluation.summarize(values))


def summaries(results: dict[str, Any]) -> dict[str, Any]:
    return {
        variant: {
            "summary": {k: {"mean": m, "ci95": h, "n": n} for k, (m, h, n) in r.summary.items()},
            "values": {k: np.reshape(v, -1).tolist() for k, v in r.metrics.items()},
        }
        for variant, r in results.items()
    }


def check_evaluation_memory(config: RunConfig, paper_test: bool = True) -> None:
    """ValueError, before training, where the paper's or robust test after it cannot fit in memory here."""
    seeds, episodes = config.run.seeds, config.run.eval_episodes
    if paper_test:
        evaluation.check_memory(1, 2 * seeds, advice="train fewer --seeds", robust=False)
    if episodes:
        evaluation.check_memory(episodes, seeds, advice="lower --eval-episodes (--resume takes another value)")
