"""The env reproduces recorded trajectories: bit for bit on the recording's JAX, within float32 rounding elsewhere."""

import jax
import numpy as np
import pytest

from tests.core import golden


@pytest.fixture(scope="module")
def recorded():
    return np.load(golden.PATH)


@pytest.fixture(scope="module")
def replayed():
    return golden.record(lambda env: env.step_autoreset)


def test_every_recorded_series_is_reproduced(recorded, replayed):
    assert set(replayed) == set(recorded.files)
    if jax.__version__ == golden.RECORDED_ON:
        differ = [k for k in recorded.files if not np.array_equal(recorded[k], replayed[k], equal_nan=True)]
        assert not differ, f"{len(differ)} of {len(recorded.files)} series differ bitwise, e.g. {differ[:4]}"
        return
    for name in recorded.files:
        want, got = recorded[name], replayed[name]
        if np.issubdtype(want.dtype, np.floating):
            bound = golden.FLOAT_TOLERANCE * np.maximum(1.0, np.abs(want))
            assert np.all(np.abs(got - want) <= bound), f"{name}: off by {np.max(np.abs(got - want)):.3g}"
        else:  # steps, terminations and truncations: exactly
            np.testing.assert_array_equal(got, want, err_msg=name)


def test_recorded_series_cover_episode_ends_and_saturated_actions(recorded):
    assert recorded["short-episodes-random-attitude/autoreset/truncated"].sum() >= 3 * golden.NUM_ENVS
    assert recorded["random-params-persistent/autoreset/truncated"].sum() >= golden.NUM_ENVS
    assert np.abs(golden.actions("linear")).max() > 1.0
