"""`import quadsim_jax` on any supported JAX: silent, no XLA flag set, and the env runs right after."""

import os
import subprocess
import sys

SCRIPT = """
import os, jax, quadsim_jax
env = quadsim_jax.make()
state = env.step(env.reset(jax.random.key(0)), jax.numpy.zeros(3))
print(repr(os.environ.get("XLA_FLAGS")), bool(jax.numpy.isfinite(state.reward)))
"""


def test_import_sets_no_xla_flag_and_prints_nothing():
    # A user's first import: no XLA flags, and none of the test run's compilation cache (a program read back from
    # it makes jax 0.9.2 log "Assume version compatibility").
    environment = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS" and not k.startswith("JAX_")}
    result = subprocess.run([sys.executable, "-W", "always", "-c", SCRIPT], env=environment, capture_output=True,
                            text=True, timeout=300)  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["None", "True"]
    assert result.stderr == ""
