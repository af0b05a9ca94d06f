"""Floating-point operations per env step counted by hand from the model and the tableau, and the machine's
float32 peak measured as a large matrix product in the same run."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from benchmarks.timing import best_seconds, compile_seconds
from quadsim_jax.config import EnvConfig
from quadsim_jax.integrators import TABLEAUX

# Arithmetic per env step outside the integrator, as `QuadSimEnv.step` (deterministic) computes it.
STEP_OVERHEAD = {
    "action_scaling": 3,
    "wrap_state_angles": 3 * 5,  # add, multiply, floor, multiply, subtract (+ the -pi folded in)
    "tracking_error": 6,
    "wrap_error_angles": 3 * 5,
    "reward": 9 * 2 + 8 + 2,  # nine weighted squares, their sum, divide by the normaliser, negate
    "soft_limit_test": 3 * 2,  # abs and compare per rate
    "time": 2,
}
STEP_OVERHEAD_FLOPS = sum(STEP_OVERHEAD.values())
FIELD_FLOPS = {True: 3 * 4, False: 3}  # per stage: each rate (I_j - I_k) w_j w_k + u, / I_i (4) or u / I_i (1)
ACTUATOR_FLOPS = 3 * 3  # per substep: u + lag (c - u) on each axis


def flops_per_env_step(config: EnvConfig) -> dict[str, int]:
    """Hand count of float operations in one env step (a multiply-add counted as 2), by part.

    As `second_order_rk_step` computes it: only the stage rates feed the vector field, so no stage angle is
    formed; the new angles are `angles + h rates + h^2 (b @ A) K` and the new rates `rates + h b K`.
    """
    tableau = TABLEAUX[config.integrator]
    nonzero = lambda weights: sum(1 for w in weights if w != 0.0)  # noqa: E731
    stage_rates = sum(3 * 2 * nonzero(row) for row in tableau.a)
    final = 3 * 2 * nonzero(tableau.b) + 3 * 2 * (1 + nonzero(tableau.b_a))
    field = tableau.stages * FIELD_FLOPS[config.nonlinear]
    per_substep = stage_rates + final + field + ACTUATOR_FLOPS
    parts = {
        "integrator_per_substep": per_substep,
        "substeps": config.substeps,
        "integrator": per_substep * config.substeps,
        "step_overhead": STEP_OVERHEAD_FLOPS,
    }
    parts["total"] = parts["integrator"] + parts["step_overhead"]
    return parts


def matmul_peak(n: int = 2048, min_total: float = 0.5) -> dict[str, Any]:
    """Measured float32 GFLOP/s of an (n, n) @ (n, n) product, 2 n^3 flops."""
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    b = jax.random.normal(jax.random.PRNGKey(1), (n, n), jnp.float32)
    compiled, _ = compile_seconds(jnp.matmul, a, b)
    seconds, reps = best_seconds(compiled, a, b, min_total=min_total)
    return {"n": n, "seconds": seconds, "reps": reps, "gflops": 2 * n**3 / seconds / 1e9}


def roofline(steps_per_s: float, peak_gflops: float, config: EnvConfig | None = None) -> dict[str, Any]:
    """Achieved GFLOP/s of the env at `steps_per_s` and its fraction of the measured matmul peak."""
    flops = flops_per_env_step(config or EnvConfig())
    achieved = steps_per_s * flops["total"] / 1e9
    return {
        "flops_per_env_step": flops,
        "achieved_gflops": achieved,
        "peak_gflops": peak_gflops,
        "fraction": achieved / peak_gflops,
    }
