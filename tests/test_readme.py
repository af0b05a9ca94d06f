"""The README's API snippet runs as written and does what its comments say."""

import pathlib
import re

import jax.numpy as jnp
import numpy as np

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_api_snippet_runs_and_its_pd_controller_reduces_the_error():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    api = next(block for block in blocks if "quadsim_jax.make(" in block)
    namespace: dict = {}
    exec(compile(api, str(README), "exec"), namespace)
    assert namespace["rewards"].shape == (250, 4096)
    start = float(jnp.abs(namespace["states"].obs[:, ::2]).mean())
    end = float(jnp.abs(namespace["final"].obs[:, ::2]).mean())
    assert end < 0.1 * start, (start, end)  # the batch example is negative feedback
    assert np.isfinite(float(namespace["trajectory"].total_reward))
