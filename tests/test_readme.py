"""The README's API snippet runs as written and does what its comments say."""

import pathlib
import re
import tempfile
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

BRAX_RECIPE = "from brax.training.agents"
README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_api_snippet_runs_and_its_pd_controller_reduces_the_error():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    api = next(block for block in blocks if "quadsim_jax.make(" in block)
    namespace: dict = {}
    exec(compile(api, str(README), "exec"), namespace)
    assert namespace["rewards"].shape == (250, 4096) and namespace["returns"].shape == (4096,)
    # "the same by hand" is the same computation: the batched API's returns, env by env
    np.testing.assert_allclose(np.asarray(namespace["returns"]), np.asarray(namespace["by_hand"]), rtol=1e-5, atol=1e-5)
    start = float(jnp.abs(namespace["states"].obs[:, ::2]).mean())
    end = float(jnp.abs(namespace["final"].obs[:, ::2]).mean())
    assert end < 0.1 * start, (start, end)  # the batch example is negative feedback
    assert np.isfinite(float(namespace["trajectory"].total_reward))


def test_every_other_python_snippet_runs_as_written(tmp_path, monkeypatch):
    """The brax recipe needs brax's own trainers (jax < 0.10): `tests/agents/test_brax_recipe.py` runs it there.
    What the snippets write to temporary folders lands in the test's own."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    others = [textwrap.dedent(block) for block in blocks if "quadsim_jax.make(" not in block]
    assert others and any(BRAX_RECIPE in block for block in others)
    needs_sb3 = [block for block in others if "stable_baselines3" in block]
    for block in (block for block in others if BRAX_RECIPE not in block and block not in needs_sb3):
        if "import rejax" in block:
            pytest.importorskip("rejax")
        exec(compile(block, str(README), "exec"), {"__name__": "__main__"})  # as a script run with python
    assert len(needs_sb3) == 1
    pytest.importorskip("stable_baselines3")  # the `sb3` extra: CI's Python 3.11 stack runs the worker example
    namespace: dict = {"__name__": "__main__"}
    exec(compile(needs_sb3[0], str(README), "exec"), namespace)
    assert namespace["venv"].num_envs == 4 and namespace["venv"].reset().shape == (4, 6)
    namespace["venv"].close()


def test_ci_runs_the_readme_test_command_and_the_slow_tests_it_leaves_out():
    quickstart = re.search(r"## Quickstart\n.*?```bash\n(.*?)```", README.read_text(), flags=re.S).group(1)
    command = next(line for line in quickstart.splitlines() if "pytest" in line).split("#")[0].strip()
    ci = (README.parent / ".ci" / "run").read_text()
    assert command.split("&& ", 1)[1] in ci  # lint, format and tests, as the README gives them
    pytest_line = command.rsplit("&& ", 1)[1]
    assert f"{pytest_line} -m slow" in ci  # the tests that `addopts` leaves out by default


@pytest.mark.skipif(hasattr(jax, "device_put_replicated"), reason="brax's own trainers run here: the recipe runs")
def test_the_brax_recipe_stops_in_one_line_where_brax_own_trainers_cannot_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (block,) = [block for block in blocks if BRAX_RECIPE in block]
    with pytest.raises(SystemExit, match=r"brax's own trainers need jax < 0\.10: pip install jax==0\.9\.2"):
        exec(compile(block, str(README), "exec"), {"__name__": "__main__"})
