"""The speed goals side by side, measured in one run against the paper-style peers measured in the same run.

    python -m benchmarks.goals [--quick] [--out DIR]

Rows: the plain jitted scan of `jax.vmap(env.step)` (the code a user writes) at 131 072 envs; the batched API
(`quadsim_jax.batched_returns`, sharded and chunked on its own) over batch sizes, in a subprocess that sees one
single-threaded host device per core (XLA reads those flags only at start-up: see docs/speed.md);
the stochastic against the deterministic variant at 16 384 envs; the speed-ups over the two paper-style peers.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time
from typing import Any

PLAIN_BATCH, RATIO_BATCH = 131072, 16384
API_BATCHES = (32768, 65536, 131072, 262144)
GOALS = {
    "plain_vmap_131072": 20e6,  # env steps/s
    "batched_api_best": 40e6,  # env steps/s
    "stochastic_slowdown_16384": 2.0,  # deterministic / stochastic steps/s, at most
    "speedup_vs_paper": 20_000.0,  # batched API best / vectorized solve_ivp peer
    "speedup_vs_paper_lean": 10_000.0,  # batched API best / scalar-field peer
}


def measure_batched_api(batch: int, num_steps: int, variant: str = "nonlinear-deterministic") -> dict[str, Any]:
    """Env steps/s of `batched_returns` under the PD policy (compile apart, best of repeated calls)."""
    import jax

    import quadsim_jax
    from benchmarks.throughput import VARIANTS, pd_policy
    from benchmarks.timing import best_seconds

    env = quadsim_jax.make(**VARIANTS[variant], t_end=num_steps / 50.0)
    policy = quadsim_jax.stateless(pd_policy)
    key = jax.random.key(0)
    start = time.perf_counter()
    jax.block_until_ready(quadsim_jax.batched_returns(env, policy, key, batch))
    first_call_s = time.perf_counter() - start
    seconds, reps = best_seconds(lambda: quadsim_jax.batched_returns(env, policy, key, batch), min_total=0.5)
    return {
        "jax": jax.__version__,
        "batch": batch,
        "num_steps": env.config.episode_steps,
        "devices": jax.local_device_count(),
        "seconds": seconds,
        "reps": reps,
        "first_call_s": first_call_s,
        "steps_per_s": batch * env.config.episode_steps / seconds,
    }


def batched_api_rows(batches, num_steps: int, devices: int) -> list[dict[str, Any]]:
    """`measure_batched_api` per batch in one fresh process with `devices` single-threaded host devices."""
    env = dict(os.environ)
    flags = f"--xla_force_host_platform_device_count={devices} --xla_cpu_multi_thread_eigen=false"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flags}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    return _in_fresh_process(["--api-batches", *map(str, batches), "--steps", str(num_steps)], env)


def plain_one_core_row(batch: int, options: dict[str, Any]) -> dict[str, Any] | None:
    """`throughput.measure` of the plain scan in a fresh process pinned to one core (None where the OS cannot pin)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    return _in_fresh_process(["--one-core", str(batch), "--options", json.dumps(options)])


def _in_fresh_process(args: list[str], env: dict[str, str] | None = None) -> Any:
    """The JSON line `python -m benchmarks.goals ARGS` prints last, run in a fresh process with `env`."""
    cmd = [sys.executable, "-m", "benchmarks.goals", *args]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _met(name: str, value: float) -> bool:
    """Whether `value` meets goal `name` (the stochastic slowdown from below, the rest from above)."""
    return value <= GOALS[name] if name.startswith("stochastic") else value >= GOALS[name]


def run(quick: bool = False, log=print) -> dict[str, Any]:
    """Every goal's measurement, the ratios and whether each goal is met."""
    from benchmarks import paper_baseline, throughput
    from benchmarks.machine_info import machine

    plain_batch, ratio_batch = (256, 256) if quick else (PLAIN_BATCH, RATIO_BATCH)
    options = {"target_env_steps": 20_000, "max_steps": 50, "min_total": 0.0} if quick else {"max_steps": 250}
    results: dict[str, Any] = {"machine": machine(), "quick": quick}
    for key, vectorized in (("paper_baseline", True), ("paper_baseline_lean", False)):
        results[key] = paper_baseline.measure(50 if quick else 500, vectorized=vectorized)
        log(f"peer {key}: {results[key]['steps_per_s']:.0f} env steps/s")
    results["plain_vmap"] = throughput.measure("nonlinear-deterministic", plain_batch, **options)
    log(f"plain vmap scan, {plain_batch} envs: {results['plain_vmap']['steps_per_s'] / 1e6:.2f} M/s")
    for variant in ("nonlinear-deterministic", "nonlinear-stochastic"):
        results[variant] = throughput.measure(variant, ratio_batch, **options)
        log(f"{variant}, {ratio_batch} envs: {results[variant]['steps_per_s'] / 1e6:.2f} M/s")
    results["plain_vmap_one_core"] = plain_one_core_row(ratio_batch, options)
    if results["plain_vmap_one_core"]:
        log(
            f"plain vmap scan pinned to one core, {ratio_batch} envs: "
            f"{results['plain_vmap_one_core']['steps_per_s'] / 1e6:.2f} M/s"
        )
    devices = os.cpu_count() or 1
    batches = (64, 128) if quick else API_BATCHES
    results["batched_api"] = batched_api_rows(batches, 10 if quick else 250, devices)
    for row in results["batched_api"]:
        log(f"batched API over {row['devices']} host devices, {row['batch']} envs: {row['steps_per_s'] / 1e6:.2f} M/s")
    best = max(row["steps_per_s"] for row in results["batched_api"])
    measured = {
        "plain_vmap_131072": results["plain_vmap"]["steps_per_s"],
        "batched_api_best": best,
        "stochastic_slowdown_16384": results["nonlinear-deterministic"]["steps_per_s"]
        / results["nonlinear-stochastic"]["steps_per_s"],
        "speedup_vs_paper": best / results["paper_baseline"]["steps_per_s"],
        "speedup_vs_paper_lean": best / results["paper_baseline_lean"]["steps_per_s"],
    }
    results["goals"] = {
        name: {
            "measured": value,
            "goal": GOALS[name],
            # a quick run measures tiny batches, which say nothing of the goals: it is not judged
            "met": None if quick else _met(name, value),
        }
        for name, value in measured.items()
    }
    for name, goal in results["goals"].items():
        verdict = "met" if goal["met"] else "NOT met"
        if quick:
            verdict = f"not judged: a quick run measures {plain_batch} envs and API batches {batches}"
        log(f"{name}: {goal['measured']:.4g} (goal {goal['goal']:.4g}) {verdict}")
    results["machine"]["load_average_end"] = os.getloadavg()
    return results


def main(argv=None) -> None:
    """The goals run, or (with --api-batches) the batched-API subprocess printing one JSON line."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.goals", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes: proves the script runs (CI)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/benchmarks"))
    parser.add_argument("--api-batches", type=int, nargs="*", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=250, help=argparse.SUPPRESS)
    parser.add_argument("--one-core", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--options", default="{}", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one_core:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # before JAX sizes its thread pool
        from benchmarks import throughput

        print(json.dumps(throughput.measure("nonlinear-deterministic", args.one_core, **json.loads(args.options))))
        return
    if args.api_batches:
        print(json.dumps([measure_batched_api(b, args.steps) for b in args.api_batches]))
        return
    results = run(args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "goals.json").write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {args.out / 'goals.json'}")


if __name__ == "__main__":
    main()
