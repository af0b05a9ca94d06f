"""The paper's step test (Table 3, Figure 2) and its robust extension for any `Policy`, with tables and plots.

- `evaluate(policy)`: the paper's test on the four variants, one episode each.
- `evaluate_robust(policy, num_episodes=...)`: random references, initial attitudes and noise seeds per variant.
- `write_tables(results, out_dir)`: Table-3-like markdown and CSV; `plot_responses(trajectories, path)`: Figure 2.

A policy argument is a `Policy` or a factory `env -> Policy` (for controllers built from an env's model).
Metrics are those of `quadsim_jax.metrics` on phi by default; computation time is the wall time of one
compiled episode rollout (compilation excluded), the median over `timing_repeats` calls.
"""

from __future__ import annotations

import csv
import math
import os
import statistics
import time
from typing import Any, Callable, NamedTuple, Union

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import metrics as metrics_lib
from quadsim_jax.env import QuadSimEnv, make_paper_eval
from quadsim_jax.rollout import Policy, Trajectory, rollout

VARIANTS: dict[str, tuple[bool, bool]] = {
    "linear deterministic": (False, False),
    "linear stochastic": (False, True),
    "nonlinear deterministic": (True, False),
    "nonlinear stochastic": (True, True),
}
FLAGS = ("rose", "settled", "terminated")
STATE_LABELS = ("phi", "phidot", "theta", "thetadot", "psi", "psidot")
STATE_UNITS = ("rad", "rad/s", "rad", "rad/s", "rad", "rad/s")

PolicyLike = Union[Policy, Callable[[QuadSimEnv], Policy]]


class EvalResult(NamedTuple):
    """Trajectories (batched in robust mode), per-episode metrics and their summary for one variant."""

    trajectory: Trajectory
    metrics: dict[str, np.ndarray]  # metric or flag -> () or (num_episodes,)
    summary: dict[str, tuple[float, float, int]]  # metric or flag fraction -> (mean, 95 % CI half-width, n)


def paper_envs(variants=tuple(VARIANTS), **env_kwargs: Any) -> dict[str, QuadSimEnv]:
    """The paper's evaluation env for each named variant; `env_kwargs` go to `make_paper_eval`."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"variants must be among {list(VARIANTS)}; got {unknown}")
    return {v: make_paper_eval(*VARIANTS[v], **env_kwargs) for v in variants}


def robust_envs(variants=tuple(VARIANTS), **env_kwargs: Any) -> dict[str, QuadSimEnv]:
    """The paper's envs with a random reference and a random initial attitude at every reset."""
    kwargs = {"reference_mode": "random", "random_initial_attitude": True, **env_kwargs}
    return paper_envs(variants, **kwargs)


def resolve_policy(policy: PolicyLike, env: QuadSimEnv) -> Policy:
    """The `Policy` itself, or the one a factory builds for `env`."""
    if isinstance(policy, Policy):
        return policy
    if callable(policy):
        built = policy(env)
        if not isinstance(built, Policy):
            raise ValueError(f"policy factory must return a quadsim_jax.Policy; got {type(built).__name__}")
        return built
    raise ValueError(f"policy must be a quadsim_jax.Policy or a callable env -> Policy; got {type(policy).__name__}")


def evaluate(
    policy: PolicyLike,
    key: jax.Array | None = None,
    variants=tuple(VARIANTS),
    axis: int = 0,
    num_steps: int | None = None,
    timing_repeats: int = 3,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, EvalResult]:
    """The paper's step test: one episode per variant, metrics on state entry `axis` (0 = phi)."""
    key = jax.random.PRNGKey(0) if key is None else key
    envs = paper_envs(variants, **(env_kwargs or {}))
    results = {}
    for name, variant_key in zip(envs, jax.random.split(key, len(envs))):
        env = envs[name]
        run = jax.jit(lambda k, env=env, pol=resolve_policy(policy, env): rollout(env, pol, k, num_steps)[0])
        trajectory, seconds = _timed(run, variant_key, timing_repeats)
        results[name] = _result(trajectory, axis, seconds)
    return results


def evaluate_robust(
    policy: PolicyLike,
    key: jax.Array | None = None,
    num_episodes: int = 100,
    variants=tuple(VARIANTS),
    axis: int = 0,
    num_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, EvalResult]:
    """`num_episodes` episodes per variant with random references, initial attitudes and noise seeds.

    Computation time is the compiled batch's wall time divided by `num_episodes`.
    """
    if num_episodes < 2:
        raise ValueError(f"num_episodes must be at least 2 for a confidence interval; got {num_episodes}")
    key = jax.random.PRNGKey(0) if key is None else key
    envs = robust_envs(variants, **(env_kwargs or {}))
    results = {}
    for name, variant_key in zip(envs, jax.random.split(key, len(envs))):
        env = envs[name]
        pol = resolve_policy(policy, env)
        run = jax.jit(jax.vmap(lambda k, env=env, pol=pol: rollout(env, pol, k, num_steps)[0]))
        keys = jax.random.split(variant_key, num_episodes)
        trajectory, seconds = _timed(run, keys, 1)
        results[name] = _result(trajectory, axis, seconds / num_episodes)
    return results


def _timed(fn, arg, repeats):
    out = jax.block_until_ready(fn(arg))
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - start)
    return out, statistics.median(times)


def _result(trajectory: Trajectory, axis: int, seconds: float) -> EvalResult:
    values = metrics_lib.episode_metrics(trajectory, axis=axis, computation_time=seconds)
    values["terminated"] = jnp.any(trajectory.terminated, axis=-1)
    values = {k: np.asarray(v) for k, v in values.items()}
    return EvalResult(trajectory, values, summarize(values))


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


def write_tables(
    results: dict[str, dict[str, EvalResult]], out_dir: str, stem: str = "comparison"
) -> tuple[str, str]:
    """Writes `results[policy][variant]` as a markdown table per variant and one long-format CSV."""
    os.makedirs(out_dir, exist_ok=True)
    policies = list(results)
    variants = list(dict.fromkeys(v for per_policy in results.values() for v in per_policy))
    rows = list(metrics_lib.METRICS) + [f"{f}_fraction" for f in FLAGS]
    lines = []
    for variant in variants:
        lines += [f"## {variant}", "", "| metric | " + " | ".join(policies) + " |"]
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


def plot_responses(
    trajectories: dict[str, dict[str, Trajectory]], path: str, axis: int = 0, episode: int = 0
) -> str:
    """Figure 2: state `axis` and its rate against time, one row per variant, one line per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if axis % 2:
        raise ValueError(f"axis must be an angle entry (0, 2 or 4); got {axis}")
    variants = list(dict.fromkeys(v for per_policy in trajectories.values() for v in per_policy))
    fig, axes = plt.subplots(len(variants), 2, figsize=(11, 2.6 * len(variants)), squeeze=False, sharex=True)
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
        for col, entry in enumerate((axis, axis + 1)):
            axes[row, col].set_title(f"{variant}: {STATE_LABELS[entry]}", fontsize=9)
            axes[row, col].set_ylabel(f"{STATE_LABELS[entry]} ({STATE_UNITS[entry]})")
            axes[row, col].grid(alpha=0.3)
    for col in range(2):
        axes[-1, col].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
