"""The exported policy on the bench: the C function's time per call and size, onnxruntime's time per call and the
JAX policy's single-observation latency, for the default network of each trainer (`python -m benchmarks`, part
`export`; alone: `python -m benchmarks.export`).

The C function is timed in C (a harness calls it in a loop and reads `clock_gettime`), so ctypes' overhead is not
counted; onnxruntime and JAX are timed from Python on one observation per call, as a controller at the bench
would call them. The weights are random: the cost of a policy does not depend on them.
"""

from __future__ import annotations

import pathlib
import shutil
import statistics
import subprocess
import tempfile
import time
from typing import Any

import jax
import numpy as np

HARNESS = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "quadsim_policy.h"

int main(int argc, char **argv) {
    long calls = argc > 1 ? atol(argv[1]) : 100000, i;
    float obs[6] = {0.3f, -1.0f, -0.2f, 0.5f, 0.1f, -0.05f}, action[3], sink = 0.0f;
    struct timespec start, end;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (i = 0; i < calls; ++i) {
        obs[i % 6] += 1e-6f;
        quadsim_policy(obs, action);
        sink += action[0];
    }
    clock_gettime(CLOCK_MONOTONIC, &end);
    printf("%.3f %g\n", ((end.tv_sec - start.tv_sec) * 1e9 + (end.tv_nsec - start.tv_nsec)) / calls, sink);
    return 0;
}
"""


def _checkpoint(algo: str, folder: pathlib.Path) -> pathlib.Path:
    """A checkpoint of `algo`'s default networks (`python -m train <algo>`'s), random weights."""
    from brax.training.acme import running_statistics, specs

    from quadsim_jax.agents import checkpoint
    from quadsim_jax.agents.checkpoint import AgentParams
    from quadsim_jax.agents.configs import RunConfig

    config = RunConfig.default(algo)
    built = checkpoint.config_network_factory(config)(6, 3, preprocess_observations_fn=running_statistics.normalize)
    normaliser = running_statistics.init_state(specs.Array((6,), np.dtype("float32")))
    key = jax.random.PRNGKey(0)
    value = built.value_network.init(key) if algo == "ppo" else None
    params = AgentParams(normaliser, built.policy_network.init(key), value)
    return checkpoint.save(folder / algo, 0, params, config)


def _median_seconds(call, repeats: int) -> float:
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(algo: str, quick: bool = False, compiler: str = "cc") -> dict[str, Any]:
    """One trainer's default policy: C (ns per call, flash and stack bytes), onnxruntime and JAX (us per call)."""
    from quadsim_jax.agents import export

    repeats = 200 if quick else 2000
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(tmp)
        source = _checkpoint(algo, folder)
        row: dict[str, Any] = {"algo": algo}
        written = export.to_c(source, folder / "c")
        row.update({k: written[k] for k in ("flash_bytes", "stack_bytes", "multiply_adds")})
        if shutil.which(compiler):
            (folder / "c" / "bench.c").write_text(HARNESS)
            binary = folder / "c" / "bench"
            sources = [str(folder / "c" / name) for name in ("bench.c", export.C_SOURCE)]
            subprocess.run([compiler, *export.C_FLAGS, "-o", str(binary), *sources, "-lm"], check=True)
            calls = 20_000 if quick else 1_000_000
            runs = [float(subprocess.run([str(binary), str(calls)], capture_output=True, text=True, check=True)
                          .stdout.split()[0]) for _ in range(5)]  # fmt: skip
            row["c_ns_per_call"] = statistics.median(runs)
            library = export.compile_c(folder / "c", compiler)
            row["c_library_bytes"] = library.stat().st_size
        obs = np.asarray([[0.3, -1.0, -0.2, 0.5, 0.1, -0.05]], np.float32)
        try:
            import onnxruntime

            model = export.to_onnx(source, folder / "onnx")
            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = 1
            session = onnxruntime.InferenceSession(model["onnx"], options, providers=["CPUExecutionProvider"])
            row["onnx_bytes"] = model["bytes"]
            row["onnx_us_per_call"] = 1e6 * _median_seconds(lambda: session.run(None, {"obs": obs}), repeats)
        except ModuleNotFoundError as missing:
            row["onnx_skipped"] = f"{missing.name} is not installed (the export extra)"
        act = jax.jit(export.action_fn(source))
        row["jax_us_per_call"] = 1e6 * _median_seconds(lambda: jax.block_until_ready(act(obs[0])), repeats)
    return row


def run(quick: bool = False, log=print) -> dict[str, Any]:
    """Every trainer's default policy (`--quick`: PPO's alone)."""
    rows = []
    for algo in ("ppo",) if quick else ("ppo", "sac", "apg"):
        rows.append(measure(algo, quick))
        row = rows[-1]
        c = f"C {row['c_ns_per_call']:.0f} ns/call" if "c_ns_per_call" in row else "C not compiled (no compiler)"
        onnx = f"onnxruntime {row['onnx_us_per_call']:.1f} us" if "onnx_us_per_call" in row else "no onnxruntime"
        log(
            f"export {algo}: {c}, {row['flash_bytes']:,d} B of weights, ~{row['stack_bytes']} B of stack, "
            f"{row['multiply_adds']:,d} multiply-adds; {onnx}; "
            f"JAX {row['jax_us_per_call']:.1f} us per observation"
        )
    return {"rows": rows}


if __name__ == "__main__":
    run()
