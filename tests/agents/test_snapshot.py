"""A run resumed from a snapshot on disk trains to the very bits of a run never stopped; other runs' are refused."""

import jax
import numpy as np
import pytest

from quadsim_jax.agents import driver, snapshot
from tests.agents.fixtures import TRAINERS


def _leaves_equal(a, b) -> None:
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac"])  # APG: tests/train/test_run_folders.py kills and resumes it
def test_a_run_resumed_from_its_snapshot_ends_where_the_run_never_stopped_ends(tmp_path, algo):
    module, config = TRAINERS[algo]
    config = config.replace(trainer={"num_evals": 3})
    path, tag = tmp_path / "snap.npz", {"config": config.to_dict(), "seeds": [0, 1], "devices": 1}
    saved = []

    def keep(state):
        saved.append(state.epochs)
        if state.epochs == 1:
            snapshot.save(path, state, tag)

    whole = module.train(config, seeds=[0, 1], snapshot=keep)
    assert saved == [1, 2]
    start = snapshot.load(path, tag)
    assert start.epochs == 1 and len(start.history) == 2  # the evaluation before training and after epoch 1
    replayed = []
    resumed = module.train(config, seeds=[0, 1], progress=replayed.append, start=start)
    _leaves_equal(whole.params, resumed.params)
    _leaves_equal(whole.best_params, resumed.best_params)
    assert resumed.best_steps == whole.best_steps
    assert [e["eval_rewards"] for e in replayed] == [e["eval_rewards"] for e in whole.history]


def test_a_snapshot_of_another_run_or_a_damaged_file_is_refused(tmp_path):
    module, config = TRAINERS["apg"]
    config = config.replace(trainer={"num_evals": 2})
    tag = {"config": config.to_dict(), "seeds": [0], "devices": 1}
    states = []
    module.train(config, seeds=[0], snapshot=states.append)
    path = tmp_path / "snap.npz"
    snapshot.save(path, states[-1], tag)
    with pytest.raises(ValueError, match="snapshot of another run \\(its seeds differ\\)"):
        snapshot.load(path, {**tag, "seeds": [1]})
    other = config.replace(network={"hidden_layer_sizes": (8,)})
    with pytest.raises(ValueError, match="training states are not this run's"):
        module.train(other, seeds=[0], start=states[-1])  # arrays of other shapes
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match=f"{path} is not a readable training snapshot"):
        snapshot.load(path, tag)
    assert not list(tmp_path.glob(".*.tmp"))  # written whole, then renamed
    assert isinstance(states[-1], driver.Snapshot)
