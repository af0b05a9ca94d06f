"""A run's TensorBoard events, as `train.run_log.RunLog` writes them through tensorboardX, read back by TensorBoard."""

import math

import pytest

from tests.train.helpers import scalars
from train.run_log import RunLog

ENTRIES = [
    {"env_steps": 0, "wall_s": 1.5, "sps": 0.0, "eval_mean": -3.25, "eval_ci95": 0.5, "eval_episodes": 4},
    {"env_steps": 40_960, "wall_s": 9.0, "sps": 4_096.0, "eval_mean": -1.5, "eval_ci95": 0.25, "eval_episodes": 4},
    {"env_steps": 2**40, "wall_s": 20.0, "sps": 1e6, "eval_mean": -0.95, "eval_ci95": math.nan, "eval_episodes": 1},
]
LOSSES = [math.nan, 1e-3, 2.5e-4]  # the first report comes before any update


def test_each_report_is_one_scalar_per_finite_value_at_its_env_step(tmp_path):
    log = RunLog(tmp_path, agent="ppo")
    for seed in (0, 3):
        for entry, loss in zip(ENTRIES, LOSSES):
            log.add(seed, {**entry, "training/loss": loss})
    log.close()
    assert sorted(p.name for p in (tmp_path / "tensorboard").iterdir()) == ["seed0", "seed3"]
    read = scalars(tmp_path / "tensorboard" / "seed3")
    assert set(read) == {"wall_s", "sps", "eval_mean", "eval_ci95", "eval_episodes", "train/loss"}
    for tag in ("wall_s", "sps", "eval_mean", "eval_episodes"):
        assert read[tag] == [(e["env_steps"], pytest.approx(e[tag], rel=1e-7)) for e in ENTRIES], tag
    assert read["eval_ci95"] == [(0, 0.5), (40_960, 0.25)]  # a non-finite value is left out
    assert read["train/loss"] == [(40_960, pytest.approx(1e-3, rel=1e-7)), (2**40, pytest.approx(2.5e-4, rel=1e-7))]
    assert scalars(tmp_path / "tensorboard" / "seed0") == read


def test_a_folder_of_several_agents_logs_each_under_its_name(tmp_path):
    log = RunLog(tmp_path)
    log.add(0, ENTRIES[1], agent="a2c")
    log.add(0, ENTRIES[1], agent="sac")
    log.close()
    for agent in ("a2c", "sac"):
        assert scalars(tmp_path / "tensorboard" / agent / "seed0")["eval_mean"] == [(40_960, -1.5)]
