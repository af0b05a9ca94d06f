"""Memory estimates, checked before allocating: a batch or a training that cannot fit is refused in one line.

The estimates count the arrays a program must hold at once (env states, recorded histories, rollout batches,
replay buffers), not XLA's temporaries: a lower bound, so a refusal is certain and a pass is not a promise.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np


def tree_bytes(tree: Any) -> int:
    """Bytes of every array (or `jax.ShapeDtypeStruct`) in `tree`."""
    return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def available_bytes() -> int:
    """Memory the local devices have: the accelerators' limits, or the host's physical memory for CPUs."""
    devices = jax.local_devices()
    if devices[0].platform != "cpu":
        limits = [(device.memory_stats() or {}).get("bytes_limit") for device in devices]
        if all(limits):
            return int(sum(limits))
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def check_fits(needed: int, what: str, advice: str) -> None:
    """Raises ValueError if `needed` bytes exceed `available_bytes()`, saying `what` needs them and `advice`."""
    have = available_bytes()
    if needed > have:
        raise ValueError(f"{what} needs at least {_gib(needed)} GiB, more than the {_gib(have)} GiB here; {advice}")


def _gib(n: int) -> str:
    return f"{n / 2**30:,.3g}"
