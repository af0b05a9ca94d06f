"""The GPU sweep, prepared to run where a GPU is available: throughput against batch size up to 4 M envs and
the sharded rollout over every local GPU, with the card named in the output.

    python -m benchmarks.gpu_sweep --out runs/benchmarks/gpu

Refuses to run without a GPU unless `--allow-cpu` (used by the tests to prove the script works).
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

GPU_BATCH_SIZES = (1, 1024, 16384, 131072, 524288, 1048576, 4194304)


def run(batch_sizes, quick: bool, log=print) -> dict[str, Any]:
    """Throughput rows for the default and stochastic variants and a sharded row over all local devices."""
    import jax

    from benchmarks import sharding, throughput
    from benchmarks.machine_info import machine

    devices = jax.devices()
    options = (
        {"target_env_steps": 20_000, "max_steps": 100, "min_total": 0.0} if quick else {"target_env_steps": 50_000_000}
    )
    rows = []
    for variant in ("nonlinear-deterministic", "nonlinear-stochastic"):
        for batch in batch_sizes:
            rows.append(throughput.measure(variant, batch, **options))
            log(throughput._describe(rows[-1]))
    batch = batch_sizes[-1] - batch_sizes[-1] % len(devices)
    sharded = sharding.measure(batch, 10 if quick else 100)
    log(f"sharded over {len(devices)} {devices[0].device_kind}: {sharded['steps_per_s'] / 1e6:.2f} M steps/s")
    return {"machine": machine(), "device_kind": devices[0].device_kind, "rows": rows, "sharded": sharded}


def main(argv=None) -> None:
    """Runs the GPU sweep and writes `gpu_results.json` under --out."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/benchmarks/gpu"))
    parser.add_argument("--quick", action="store_true", help="one small batch, a few steps")
    parser.add_argument("--allow-cpu", action="store_true", help="run even if JAX sees no GPU")
    args = parser.parse_args(argv)
    import jax

    if jax.default_backend() != "gpu" and not args.allow_cpu:
        raise SystemExit(f"no GPU visible to JAX (backend {jax.default_backend()!r}); pass --allow-cpu to run anyway")
    results = run((16,) if args.quick else GPU_BATCH_SIZES, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_results.json").write_text(json.dumps(results, indent=2))
    print(f"wrote {args.out / 'gpu_results.json'}")


if __name__ == "__main__":
    main()
