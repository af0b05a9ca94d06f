"""The GPU sweep, one prepared script for a GPU machine: env steps/s and compile seconds from 1 to 2^24 envs,
deterministic and stochastic, the batched API, and PPO training steps/s where brax can run.

    python -m benchmarks.gpu_sweep --out runs/benchmarks/gpu

Needs only JAX (0.9.2 to 0.12, CUDA wheels as `pip install -e ".[cuda12]"` or `".[cuda13]"` give them), flax
and the core (no gymnasium, brax or matplotlib); every row records the JAX version. The PPO row needs brax
0.14.2 installed (the trainer is this project's, `quadsim_jax.agents.ppo`, with brax's PPO losses and networks,
which run on every supported JAX): the row records what happened, its error included.
Refuses to run without a GPU unless `--allow-cpu` (used by the tests to prove the script works).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import time
from typing import Any

GPU_BATCH_SIZES = (1, 2**10, 2**14, 2**17, 2**20, 2**22, 2**24)
API_BATCH_SIZES = (2**20, 2**22)
GOAL_STEPS_PER_S = 1e9  # one H100-class GPU, the nonlinear deterministic env
PPO_ARGS = ("--num-timesteps", "20000000", "--num-envs", "8192", "--batch-size", "1024", "--num-evals", "3")


def run(batch_sizes, api_batch_sizes, quick: bool, log=print) -> dict[str, Any]:
    """Throughput rows of both nonlinear variants, batched-API rows, and the PPO row."""
    import jax

    from benchmarks import goals, throughput
    from benchmarks.machine_info import machine

    devices = jax.devices()
    options = (
        {"target_env_steps": 20_000, "max_steps": 100, "min_total": 0.0} if quick else {"target_env_steps": 200_000_000}
    )
    rows = []
    for variant in ("nonlinear-deterministic", "nonlinear-stochastic"):
        for batch in batch_sizes:
            rows.append(throughput.measure(variant, batch, **options))
            log(throughput._describe(rows[-1]))
    api = []
    for batch in api_batch_sizes:
        api.append(goals.measure_batched_api(batch, 10 if quick else 250))
        log(f"batched_returns, {batch} envs: {api[-1]['steps_per_s'] / 1e6:.1f} M/s")
    deterministic = [r["steps_per_s"] for r in rows if r["variant"] == "nonlinear-deterministic"]
    best = max(deterministic + [r["steps_per_s"] for r in api])
    return {
        "machine": machine(),
        "device_kind": devices[0].device_kind,
        "rows": rows,
        "batched_api": api,
        "best_steps_per_s": best,
        "goal_steps_per_s": GOAL_STEPS_PER_S,
        "ppo": None if quick else ppo_row(log),
    }


def ppo_row(log=print, timeout: float = 240.0) -> dict[str, Any]:
    """`python -m train ppo` on the GPU with a large batch: steps/s, or the reason it could not run."""
    start = time.perf_counter()
    try:
        from benchmarks import training

        row = training.measure("ppo", PPO_ARGS, timeout=timeout)
    except subprocess.CalledProcessError as error:
        row = {"error": f"exit {error.returncode}", "stderr_tail": (error.stderr or "")[-2000:]}
    except Exception as error:  # recorded, never lost: the sweep's other rows stand on their own
        row = {"error": repr(error)}
    row["wall_s"] = time.perf_counter() - start
    log(f"ppo: {row.get('steps_per_s_after_compile') or row.get('error')}")
    return row


def main(argv=None) -> None:
    """Runs the GPU sweep and writes `gpu_results.json` under --out."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/benchmarks/gpu"))
    parser.add_argument("--quick", action="store_true", help="one small batch, a few steps, no PPO")
    parser.add_argument("--allow-cpu", action="store_true", help="run even if JAX sees no GPU")
    args = parser.parse_args(argv)
    import jax

    if jax.default_backend() != "gpu" and not args.allow_cpu:
        raise SystemExit(f"no GPU visible to JAX (backend {jax.default_backend()!r}); pass --allow-cpu to run anyway")
    sizes = ((16,), (32,)) if args.quick else (GPU_BATCH_SIZES, API_BATCH_SIZES)
    results = run(*sizes, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_results.json").write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {args.out / 'gpu_results.json'}")


if __name__ == "__main__":
    main()
