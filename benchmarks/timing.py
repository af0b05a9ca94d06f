"""Wall-clock helpers shared by the benchmarks: compile apart, then the best of repeated timed calls."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import jax


def compile_seconds(fn: Callable, *args: Any) -> tuple[Any, float]:
    """`jax.jit(fn).lower(*args).compile()` and the seconds it took."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def best_seconds(compiled: Callable, *args: Any, min_total: float = 0.3, max_reps: int = 20) -> tuple[float, int]:
    """Best wall time of one call, repeating until `min_total` seconds were spent (after one warm call)."""
    jax.block_until_ready(compiled(*args))
    best, total, reps = float("inf"), 0.0, 0
    while reps < max_reps and (total < min_total or reps < 2):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        elapsed = time.perf_counter() - start
        best, total, reps = min(best, elapsed), total + elapsed, reps + 1
    return best, reps
