"""The one XLA:CPU flag the package sets, while JAX has not yet started its CPU backend.

XLA:CPU's fusion emitters (jax 0.9) can compile the env's scan loops into code far slower than the
classic emitters (a 10-step nonlinear rollout once took 8.6 s instead of 0.3 ms). XLA reads `XLA_FLAGS` only
when a backend starts, so the flag is added at `import quadsim_jax` if no backend runs yet; if one does, a
warning says so. Set `QUADSIM_JAX_KEEP_XLA_FLAGS=1` to leave `XLA_FLAGS` untouched.
"""

from __future__ import annotations

import os
import sys
import warnings

FLAG = "--xla_cpu_use_fusion_emitters=false"
OPT_OUT = "QUADSIM_JAX_KEEP_XLA_FLAGS"


def backends_started() -> bool:
    """Whether JAX has already started a backend (after which `XLA_FLAGS` has no effect)."""
    if "jax" not in sys.modules:
        return False
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


def set_cpu_flags() -> bool:
    """Adds `FLAG` to `XLA_FLAGS` unless opted out or already set; returns whether it is in effect."""
    flags = os.environ.get("XLA_FLAGS", "")
    name = FLAG.split("=")[0]
    if os.environ.get(OPT_OUT) or name in flags:
        return FLAG in flags
    if backends_started():
        warnings.warn(
            f"quadsim_jax was imported after JAX started its backend, so it could not add {FLAG} to XLA_FLAGS: "
            "XLA:CPU's fusion emitters can make the env's compiled loops much slower. Import quadsim_jax "
            f"before running JAX code, or set XLA_FLAGS='{FLAG}' before starting Python "
            f"({OPT_OUT}=1 silences this).",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
