"""Rollouts sharded over several devices with `jax.sharding`; on CPU, host devices forced per subprocess.

`python -m benchmarks.sharding --devices N` must start a fresh process: XLA reads
`--xla_force_host_platform_device_count` once, at start-up, so `sweep` runs one subprocess per device count.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Any

# Total batch sizes per forced host device count: small batches (cache-resident per core) on 1 and 2 devices.
SWEEP = {1: (8192, 16384, 65536), 2: (8192, 16384, 65536), 4: (65536,), 8: (65536,)}
QUICK_SWEEP = {1: (64,), 2: (64,)}
TARGET_ENV_STEPS = 2_600_000  # per timed call


def measure(batch: int, num_steps: int, variant: str = "nonlinear_deterministic", min_total: float = 0.3) -> dict[str, Any]:
    """Env steps/s of a scan over `batch` envs split evenly over every visible device along a mesh axis."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    import quadsim_jax
    from benchmarks.throughput import VARIANTS, batched_states, rollout_fn
    from benchmarks.timing import best_seconds

    devices = jax.devices()
    env = quadsim_jax.make(**VARIANTS[variant])
    states, axes = batched_states(env, jax.random.PRNGKey(0), batch, shared_params=True)
    mesh = Mesh(devices, ("env",))
    batched = NamedSharding(mesh, PartitionSpec("env"))
    replicated = NamedSharding(mesh, PartitionSpec())
    shardings = jax.tree.map(lambda axis: replicated if axis is None else batched, axes, is_leaf=lambda a: a is None)
    states = jax.device_put(states, shardings)
    run = jax.jit(rollout_fn(env, axes, num_steps), in_shardings=(shardings,), out_shardings=shardings)
    compiled = run.lower(states).compile()
    seconds, reps = best_seconds(compiled, states, min_total=min_total)
    return {
        "devices": len(devices),
        "platform": devices[0].platform,
        "device_kind": devices[0].device_kind,
        "batch": batch,
        "num_steps": num_steps,
        "reps": reps,
        "seconds": seconds,
        "steps_per_s": batch * num_steps / seconds,
    }


def run_subprocess(devices: int, batch: int, num_steps: int, timeout: float = 300.0) -> dict[str, Any]:
    """`measure` in a fresh process that sees `devices` forced host (CPU) devices, one thread per kernel.

    Single-threaded kernels on one device per core beat XLA's intra-op threading here (see RESULTS.md).
    """
    env = dict(os.environ)
    flags = f"--xla_force_host_platform_device_count={devices} --xla_cpu_multi_thread_eigen=false"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flags}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    cmd = [sys.executable, "-m", "benchmarks.sharding", "--devices", str(devices), "--batch", str(batch), "--steps", str(num_steps)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def sweep(quick: bool = False, log=print) -> dict[str, Any]:
    """Steps/s over forced host device counts and total batch sizes."""
    rows = []
    for n, batches in (QUICK_SWEEP if quick else SWEEP).items():
        for batch in batches:
            steps = 20 if quick else max(40, TARGET_ENV_STEPS // batch)
            rows.append(run_subprocess(n, batch, steps))
            log(f"sharded over {n} host device(s), batch {batch}: {rows[-1]['steps_per_s'] / 1e6:.3f} M steps/s")
    return {"rows": rows}


def main(argv=None) -> None:
    """Entry point of the per-device-count subprocess: prints one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--devices", type=int, required=True, help="device count the caller forced (checked)")
    parser.add_argument("--batch", type=int, default=65536)
    parser.add_argument("--steps", type=int, default=40)
    args = parser.parse_args(argv)
    import jax

    if jax.device_count() != args.devices:
        raise SystemExit(f"expected {args.devices} devices, JAX sees {jax.device_count()}; set XLA_FLAGS first")
    if args.batch % args.devices:
        raise SystemExit(f"--batch {args.batch} must divide evenly over {args.devices} devices")
    print(json.dumps(measure(args.batch, args.steps)))


if __name__ == "__main__":
    main()
