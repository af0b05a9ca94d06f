"""The env reproduces trajectories recorded before its state was slimmed, bit for bit (`tests/core/golden.py`)."""

import numpy as np
import pytest

from tests.core import golden


@pytest.fixture(scope="module")
def recorded():
    return np.load(golden.PATH)


@pytest.fixture(scope="module")
def replayed():
    return golden.record(lambda env: env.step_autoreset)


def test_every_recorded_series_is_reproduced_bitwise(recorded, replayed):
    assert set(replayed) == set(recorded.files)
    differ = [k for k in recorded.files if not np.array_equal(recorded[k], replayed[k], equal_nan=True)]
    assert not differ, f"{len(differ)} of {len(recorded.files)} series differ, e.g. {differ[:4]}"


def test_recorded_series_cover_episode_ends_and_saturated_actions(recorded):
    assert recorded["short-episodes-random-attitude/autoreset/truncated"].sum() >= 3 * golden.NUM_ENVS
    assert recorded["random-params-persistent/autoreset/truncated"].sum() >= golden.NUM_ENVS
    assert np.abs(golden.actions("linear")).max() > 1.0
