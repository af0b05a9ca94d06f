"""The package's one XLA:CPU flag: set before JAX starts, a warning naming it when too late, an opt-out."""

import os
import subprocess
import sys

import pytest

FLAG = "--xla_cpu_use_fusion_emitters=false"


def _run(script: str, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "QUADSIM_JAX_KEEP_XLA_FLAGS")}
    environment.update(env)
    return subprocess.run([sys.executable, "-W", "always", "-c", script], env=environment, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


@pytest.mark.parametrize(
    "script, opt_out, flag_set, warned",
    [
        ("import os, quadsim_jax; print(os.environ.get('XLA_FLAGS', ''))", "", True, False),
        ("import os, quadsim_jax; print(os.environ.get('XLA_FLAGS', ''))", "1", False, False),
        ("import os, jax; jax.numpy.zeros(1); import quadsim_jax; print(os.environ.get('XLA_FLAGS', ''))", "", False,
         True),
    ],
    ids=["before-jax", "opted-out", "after-jax-started"],
)  # fmt: skip
def test_flag_is_set_once_before_jax_starts_and_a_late_import_warns(script, opt_out, flag_set, warned):
    result = _run(script, **({"QUADSIM_JAX_KEEP_XLA_FLAGS": opt_out} if opt_out else {}))
    assert result.returncode == 0, result.stderr[-2000:]
    assert (FLAG in result.stdout) == flag_set
    late = "RuntimeWarning" in result.stderr and FLAG in result.stderr and "QUADSIM_JAX_KEEP_XLA_FLAGS" in result.stderr
    assert late == warned, result.stderr[-2000:]
