"""The machine, the software versions and the load, recorded with every result."""

from __future__ import annotations

import os
import platform as _platform
import subprocess
from typing import Any


def cpu_model() -> str:
    """CPU model name from lscpu (or the platform module where lscpu is missing)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return _platform.processor()
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return _platform.processor()


def machine() -> dict[str, Any]:
    """CPU, core count, load average, devices and versions of the packages the benchmarks use."""
    import jax
    import numpy
    import scipy

    import quadsim_jax

    return {
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "python": _platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jax.lib.__version__ if hasattr(jax.lib, "__version__") else jax.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "quadsim_jax": quadsim_jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
