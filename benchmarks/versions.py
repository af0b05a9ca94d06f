"""The speed and training rows under several installed JAX stacks, side by side in one run.

    python -m benchmarks.versions --python OLD/bin/python --python NEW/bin/python [--rounds 2] [--rewards]
        [--algos ppo,sac,apg] [--quick] [--out DIR] [--results benchmarks/RESULTS.md]

Each interpreter runs the rows in fresh processes of its own, the stacks taking turns round by round so that
both see the same load; each speed figure is the best over the rounds. Rows: the plain jitted scan of
`jax.vmap(env.step)` at 1 024 / 16 384 / 131 072 envs (nonlinear deterministic), its compile seconds, the
stochastic slowdown at 16 384 envs, the batched API's best over one single-threaded host device per core, the
default `python -m train ppo` end to end and, with `--rewards`, the paper-test reward of PPO, SAC and APG (or
`--algos`) over seeds 0-4 (`python -m train ALGO --seeds 5`, each seed's best checkpoint, nonlinear deterministic).
`--results` replaces the section between the `versions` markers of that file with the table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any

PLAIN_BATCHES = (1024, 16384, 131072)
API_BATCHES = (65536, 131072)
ALGORITHMS = ("ppo", "sac", "apg")
SEEDS = 5
MARKERS = ("<!-- versions:start -->", "<!-- versions:end -->")


def speed_row(quick: bool) -> dict[str, Any]:
    """This interpreter's speed rows (run inside the interpreter under test)."""
    import jax

    from benchmarks import goals, throughput

    options = {"target_env_steps": 20_000, "max_steps": 20, "min_total": 0.0} if quick else {"max_steps": 250}
    batches = (64, 256, 512) if quick else PLAIN_BATCHES
    plain = {b: throughput.measure("nonlinear-deterministic", b, **options) for b in batches}
    ratio_batch = batches[1]
    stochastic = throughput.measure("nonlinear-stochastic", ratio_batch, **options)
    api = goals.batched_api_rows((64,) if quick else API_BATCHES, 10 if quick else 250, os.cpu_count() or 1)
    return {
        "jax": jax.__version__,
        "python": sys.version.split()[0],
        "plain": {str(b): r["steps_per_s"] for b, r in plain.items()},
        "compile_s": plain[ratio_batch]["compile_s"],
        "stochastic_slowdown": plain[ratio_batch]["steps_per_s"] / stochastic["steps_per_s"],
        "batched_api": max(r["steps_per_s"] for r in api),
    }


def _run_json(python: str, args: list[str], timeout: float) -> Any:
    """The JSON line `python -m benchmarks.versions ARGS` prints last, under interpreter `python`."""
    cmd = [python, "-m", "benchmarks.versions", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


QUICK_BUDGETS = {  # a few thousand env steps each: proves the path runs (tests)
    "ppo": ["--num-timesteps", "5120", "--batch-size", "32", "--num-minibatches", "4"],
    "sac": ["--num-timesteps", "4000", "--min-replay-size", "256", "--grad-updates-per-step", "1"],
    "apg": ["--num-timesteps", "4000", "--horizon-length", "8"],
}


def seed_rewards(python: str, algo: str, quick: bool) -> list[float]:
    """Paper-test total reward per seed of `python -m train ALGO --seeds 5` (best checkpoints)."""
    extra = ["--num-envs", "32", "--num-evals", "2", *QUICK_BUDGETS[algo]] if quick else []
    seeds = 2 if quick else SEEDS
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [python, "-m", "train", algo, "--seeds", str(seeds), "--out", f"{tmp}/run"]
        cmd += ["--compilation-cache", f"{tmp}/cache", *extra]
        subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=True)
        metrics = json.loads(pathlib.Path(tmp, "run", "metrics.json").read_text())
    paper = metrics.get("paper_test_best", metrics["paper_test"])
    return paper["nonlinear-deterministic"]["values"]["total_reward"]


def run(pythons: list[str], rounds: int, rewards: tuple[str, ...], quick: bool, log=print) -> dict[str, Any]:
    """Every stack's rows, the stacks alternating within each round; `rewards` names the algorithms to train."""
    from benchmarks import training
    from benchmarks.machine_info import cpu_model

    stacks: dict[str, dict[str, Any]] = {}
    for round_index in range(rounds):
        for python in pythons:
            row = _run_json(python, ["--speed-row"] + (["--quick"] if quick else []), timeout=1800)
            row["train_ppo_s"] = training.measure("ppo", training.QUICK_ARGS if quick else (), python=python)[
                "command_s"
            ]
            log(f"round {round_index + 1}, jax {row['jax']}: {json.dumps(row)}")
            best = stacks.setdefault(python, row)
            if best is not row:
                _keep_best(best, row)
    for algo in rewards:
        for python in pythons:
            stacks[python].setdefault("rewards", {})[algo] = seed_rewards(python, algo, quick)
            log(f"jax {stacks[python]['jax']} {algo}: {stacks[python]['rewards'][algo]}")
    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "rounds": rounds,
        "quick": quick,
        "stacks": list(stacks.values()),
    }


def _keep_best(best: dict[str, Any], row: dict[str, Any]) -> None:
    """Faster figures of `row` into `best`: higher rates, lower seconds and slowdowns."""
    best["plain"] = {b: max(v, row["plain"][b]) for b, v in best["plain"].items()}
    best["batched_api"] = max(best["batched_api"], row["batched_api"])
    for key in ("compile_s", "stochastic_slowdown", "train_ppo_s"):
        best[key] = min(best[key], row[key])


def markdown(results: dict[str, Any]) -> str:
    """The side-by-side table, one column per stack, ratios against the first stack."""
    stacks = results["stacks"]
    base = stacks[0]
    header = "| row | " + " | ".join(f"jax {s['jax']} (Python {s['python']})" for s in stacks) + " |"
    lines = [header, "|---|" + "---|" * len(stacks)]

    def add(label, value, fmt, higher_is_better=True):
        cells = []
        for s in stacks:
            v, b = value(s), value(base)
            ratio = "" if s is base else f" ({v / b if higher_is_better else b / v:.2f}x)"
            cells.append(fmt(v) + ratio)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    for batch in base["plain"]:
        add(f"plain scan, {int(batch):,} envs (M env steps/s)", lambda s, b=batch: s["plain"][b] / 1e6, "{:.2f}".format)
    add("compile of that scan (s)", lambda s: s["compile_s"], "{:.2f}".format, higher_is_better=False)
    add("stochastic slowdown (det / sto)", lambda s: s["stochastic_slowdown"], "{:.2f}".format, False)
    add("batched API, best (M env steps/s)", lambda s: s["batched_api"] / 1e6, "{:.2f}".format)
    add("`python -m train ppo`, whole command (s)", lambda s: s["train_ppo_s"], "{:.1f}".format, False)
    for algo in ALGORITHMS:
        if all(algo in s.get("rewards", {}) for s in stacks):
            lines.append(f"| {algo.upper()} paper test, seeds 0-{len(base['rewards'][algo]) - 1} | " + " | ".join(
                _mean_ci(s["rewards"][algo]) for s in stacks) + " |")  # fmt: skip
    ratio_note = "ratios against the first column (above 1: faster)"
    head = f"{results['date']}, {results['cpu']} ({results['cpu_count']} cores), best of {results['rounds']} rounds;"
    return "\n".join([f"{head} {ratio_note}.", "", *lines])


def _mean_ci(values: list[float]) -> str:
    """mean [95 % t CI] (worst)."""
    from quadsim_jax.evaluation.statistics import mean_ci

    mean, low, high = mean_ci(values)
    return f"{mean:.3f} [{low:.3f}, {high:.3f}] (worst {min(values):.3f})"


def write_section(path: pathlib.Path, text: str) -> None:
    """Replaces the text between the markers in `path` (appends a marked section where there is none)."""
    start, end = MARKERS
    body = path.read_text() if path.exists() else ""
    block = f"{start}\n{text}\n{end}"
    if start in body and end in body:
        body = body[: body.index(start)] + block + body[body.index(end) + len(end) :]
    else:
        body = body.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(body)


def main(argv=None) -> None:
    """The side-by-side run, or (with --speed-row) one interpreter's speed rows as a JSON line."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.versions", description=__doc__.splitlines()[0])
    parser.add_argument("--python", action="append", default=[], help="an interpreter with a JAX stack (repeat)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--rewards", action="store_true", help="also train each of --algos on 5 seeds per stack")
    parser.add_argument("--algos", default=",".join(ALGORITHMS), help="the algorithms --rewards trains")
    parser.add_argument("--quick", action="store_true", help="tiny sizes: proves the script runs (tests)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/benchmarks"))
    parser.add_argument("--results", type=pathlib.Path, help="a markdown file whose versions section to replace")
    parser.add_argument("--speed-row", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.speed_row:
        print(json.dumps(speed_row(args.quick)))
        return
    if not args.python:
        parser.error("give at least one --python")
    algos = tuple(a for a in args.algos.split(",") if a) if args.rewards else ()
    unknown = set(algos) - set(ALGORITHMS)
    if unknown:
        parser.error(f"--algos: unknown {sorted(unknown)}; choose from {', '.join(ALGORITHMS)}")
    results = run(args.python, args.rounds, algos, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "versions.json").write_text(json.dumps(results, indent=2))
    table = markdown(results)
    print(table)
    if args.results:
        write_section(args.results, table)


if __name__ == "__main__":
    main()
