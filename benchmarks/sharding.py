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
# Large batches in cache-sized chunks per device (`rollout_fn(chunk_size=...)` inside `shard_map`).
CHUNK_SIZE = 8192
CHUNKED_SWEEP = {1: (131072,), 2: (65536, 131072)}
QUICK_CHUNKED_SWEEP = {2: (64,)}
QUICK_CHUNK_SIZE = 16
TARGET_ENV_STEPS = 2_600_000  # per timed call


def measure(
    batch: int,
    num_steps: int,
    variant: str = "nonlinear-deterministic",
    min_total: float = 0.3,
    chunk_size: int | None = None,
) -> dict[str, Any]:
    """Env steps/s of a scan over `batch` envs split evenly over every visible device along a mesh axis.

    With `chunk_size`, each device runs its share `chunk_size` envs at a time (a `shard_map` of the chunked
    rollout), so each chunk's arrays stay in its core's cache.
    """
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
    if chunk_size is None:
        run = jax.jit(rollout_fn(env, axes, num_steps), in_shardings=(shardings,), out_shardings=shardings)
    else:
        specs = jax.tree.map(lambda s: s.spec, shardings)
        local = rollout_fn(env, axes, num_steps, chunk_size=chunk_size)
        run = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(specs,), out_specs=specs))
    compiled = run.lower(states).compile()
    seconds, reps = best_seconds(compiled, states, min_total=min_total)
    return {
        "devices": len(devices),
        "platform": devices[0].platform,
        "device_kind": devices[0].device_kind,
        "batch": batch,
        "chunk_size": chunk_size,
        "num_steps": num_steps,
        "reps": reps,
        "seconds": seconds,
        "steps_per_s": batch * num_steps / seconds,
    }


def run_subprocess(
    devices: int, batch: int, num_steps: int, chunk_size: int | None = None, timeout: float = 300.0
) -> dict[str, Any]:
    """`measure` in a fresh process that sees `devices` forced host (CPU) devices, one thread per kernel.

    Single-threaded kernels on one device per core beat XLA's intra-op threading here (see RESULTS.md).
    """
    env = dict(os.environ)
    flags = f"--xla_force_host_platform_device_count={devices} --xla_cpu_multi_thread_eigen=false"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flags}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    cmd = [sys.executable, "-m", "benchmarks.sharding", "--devices", str(devices), "--batch", str(batch)]
    cmd += ["--steps", str(num_steps)] + (["--chunk-size", str(chunk_size)] if chunk_size else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def sweep(quick: bool = False, log=print) -> dict[str, Any]:
    """Steps/s over forced host device counts and total batch sizes."""
    rows = []
    chunk = QUICK_CHUNK_SIZE if quick else CHUNK_SIZE
    plain = [(n, b, None) for n, batches in (QUICK_SWEEP if quick else SWEEP).items() for b in batches]
    chunks = [
        (n, b, chunk) for n, batches in (QUICK_CHUNKED_SWEEP if quick else CHUNKED_SWEEP).items() for b in batches
    ]
    for n, batch, chunk_size in plain + chunks:
        steps = 20 if quick else max(40, TARGET_ENV_STEPS // batch)
        rows.append(run_subprocess(n, batch, steps, chunk_size))
        how = f" in {chunk_size}-env chunks" if chunk_size else ""
        log(f"sharded over {n} host device(s), batch {batch}{how}: {rows[-1]['steps_per_s'] / 1e6:.3f} M steps/s")
    return {"rows": rows}


def main(argv=None) -> None:
    """Entry point of the per-device-count subprocess: prints one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--devices", type=int, required=True, help="device count the caller forced (checked)")
    parser.add_argument("--batch", type=int, default=65536)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--chunk-size", type=int, default=None, help="envs per chunk on each device (default: all)")
    args = parser.parse_args(argv)
    import jax

    if jax.device_count() != args.devices:
        raise SystemExit(f"expected {args.devices} devices, JAX sees {jax.device_count()}; set XLA_FLAGS first")
    if args.batch % args.devices:
        raise SystemExit(f"--batch {args.batch} must divide evenly over {args.devices} devices")
    if args.chunk_size is not None and (args.batch // args.devices) % args.chunk_size:
        raise SystemExit(f"--chunk-size {args.chunk_size} must divide each device's {args.batch // args.devices} envs")
    print(json.dumps(measure(args.batch, args.steps, chunk_size=args.chunk_size)))


if __name__ == "__main__":
    main()
