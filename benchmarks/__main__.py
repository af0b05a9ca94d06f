"""`python -m benchmarks [--quick] [--out DIR] [--skip PART ...]`: every benchmark, JSON and a plot."""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from typing import Any

PARTS = ("goals", "throughput", "roofline", "paper_baseline", "sharding", "adapters", "training", "export")
# The paper-style peers: (result key, speed-up key, `vectorized`, label); the first calls solve_ivp as the
# original QuadSim code does, the second is the leaner scalar-field restatement.
PEERS = (
    ("paper_baseline", "speedup_vs_paper", True, "solve_ivp vectorized as the original"),
    ("paper_baseline_lean", "speedup_vs_paper_lean", False, "scalar field"),
)


def run(quick: bool, skip=(), log=print) -> dict[str, Any]:
    """Runs the selected parts in this process (sharding and training in subprocesses); returns the results."""
    from benchmarks import goals, paper_baseline, roofline, sharding, throughput, training
    from benchmarks.machine_info import machine
    from quadsim_jax.config import EnvConfig

    results: dict[str, Any] = {
        "quick": quick,
        "machine": machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if "goals" not in skip:  # first, on a machine not yet warmed by the other parts
        results["goals"] = goals.run(quick=quick, log=log)
    if "paper_baseline" not in skip:
        for key, _, vectorized, label in PEERS:
            results[key] = paper_baseline.measure(50 if quick else 500, vectorized=vectorized)
            log(f"paper-style numpy/scipy env, {label}: {results[key]['steps_per_s']:.0f} steps/s")
    if "throughput" not in skip:
        results["throughput"] = throughput.sweep(quick=quick, log=log)
    if "roofline" not in skip:
        peak = roofline.matmul_peak(n=512 if quick else 2048)
        log(f"float32 matmul peak: {peak['gflops']:.1f} GFLOP/s")
        results["roofline"] = {"matmul": peak}
        if "throughput" in results:
            best = max(
                (
                    r
                    for r in results["throughput"]["rows"]
                    if r["variant"] == "nonlinear-deterministic" and r["shared_params"] and not r["autoreset"]
                ),
                key=lambda r: r["steps_per_s"],
            )
            results["roofline"].update(
                best_batch=best["batch"], **roofline.roofline(best["steps_per_s"], peak["gflops"], EnvConfig())
            )
            achieved, fraction = results["roofline"]["achieved_gflops"], results["roofline"]["fraction"]
            log(f"roofline: {achieved:.1f} GFLOP/s = {100 * fraction:.1f} % of peak")
    if "throughput" in results and "paper_baseline" in results:
        rows = [
            r for r in results["throughput"]["rows"] if r["variant"] == "nonlinear-deterministic" and not r["autoreset"]
        ]
        best, one = max(r["steps_per_s"] for r in rows), max(r["steps_per_s"] for r in rows if r["batch"] == 1)
        for name, peer in _peers(results):
            results[name] = {"best_batch": best / peer, "one_env": one / peer}
        log(f"speed-up over the paper-style env: {_ratios(results, 'best_batch')} (best batch)")
    if "sharding" not in skip:
        results["sharding"] = sharding.sweep(quick=quick, log=log)
        if "paper_baseline" in results:
            best = max(r["steps_per_s"] for r in results["sharding"]["rows"])
            for name, peer in _peers(results):
                results[name] = {**results.get(name, {}), "best_sharded": best / peer}
            log(f"speed-up over the paper-style env, sharded over host devices: {_ratios(results, 'best_sharded')}")
    if "adapters" not in skip:
        results["adapters"] = _adapters(quick, log)
    if "training" not in skip:
        results["training"] = training.sweep(quick=quick, log=log)
    if "export" not in skip:
        from benchmarks import export

        results["export"] = export.run(quick=quick, log=log)
    results["machine"]["load_average_end"] = __import__("os").getloadavg()
    return results


def _peers(results: dict[str, Any]) -> list[tuple[str, float]]:
    """(speed-up key, steps/s) of each peer measured."""
    return [(speedup, results[key]["steps_per_s"]) for key, speedup, _, _ in PEERS if key in results]


def _ratios(results: dict[str, Any], key: str) -> str:
    return ", ".join(f"{results[speedup][key]:.0f}x ({label})" for _, speedup, _, label in PEERS if speedup in results)


def _adapters(quick: bool, log) -> dict[str, Any]:
    try:
        from benchmarks.adapters import benchmark_adapters
    except ImportError as error:
        log(f"adapters skipped: {error}")
        return {"skipped": str(error)}
    try:
        out = benchmark_adapters(num_envs=64 if quick else 1024, seconds=0.2 if quick else 2.0)
    except Exception as error:  # an adapter bug is recorded with the results rather than losing the run
        log(f"adapters failed: {error!r}")
        return {"error": repr(error)}
    for name in ("single", "vector_small", "vector", "sb3"):
        if name in out:
            rate = out[name].get("env_steps_per_s", out[name].get("steps_per_s"))
            log(f"adapter {name}: {rate:.0f} env steps/s")
    log(f"adapter render: a {out['render']['frames']}-frame episode in {out['render']['seconds']:.2f} s")
    return out


def main(argv=None) -> None:
    """Parses the command line, runs, writes results.json and throughput.png under --out."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="tiny sizes: proves the benchmarks run (CI)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/benchmarks"))
    parser.add_argument("--skip", nargs="*", default=[], choices=PARTS, help="parts to leave out")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = run(args.quick, skip=tuple(args.skip))
    results["wall_s"] = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2, default=float))
    if "throughput" in results:
        from benchmarks.plot import plot_throughput

        plot_throughput(results, args.out / "throughput.png")
    print(f"wrote {args.out / 'results.json'} in {results['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
