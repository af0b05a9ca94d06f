"""The comparison command end to end on a short horizon, and the evaluation helpers it relies on."""

import csv
import math
import shutil

import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax import evaluation, stateless
from quadsim_jax.variants import PAPER_INITIAL_STATE, PAPER_REFERENCE
from train import compare


def test_compare_command_writes_tables_and_figure(tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = [
        "--out",
        str(out),
        "--controllers",
        "PID,LQR",
        "--t-end",
        "0.4",
        "--robust",
        "3",
        "--variants",
        "linear-deterministic,nonlinear-stochastic",
        "--timing-repeats",
        "1",
    ]
    assert compare.main("compare", argv) == 0
    assert "[2/2] LQR" in capsys.readouterr().out
    for name in ("comparison.md", "comparison.csv", "figure2.png", "robust.md", "robust.csv", "attitude_PID.gif"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "comparison.csv") as f:
        rows = list(csv.DictReader(f))
    policies = {r["policy"] for r in rows}
    variants = {r["variant"] for r in rows}
    assert policies == {"PID", "LQR"} and variants == {"linear-deterministic", "nonlinear-stochastic"}
    with open(out / "robust.csv") as f:
        robust = [r for r in csv.DictReader(f) if r["metric"] == "total_reward"]
    assert all(int(r["n"]) == 3 and math.isfinite(float(r["ci95"])) for r in robust)
    table = (out / "comparison.md").read_text()
    assert "## linear deterministic" in table and "| rise time (s) |" in table


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--controllers", "Bogus"], "--controllers"),
        (["--variants", "linear"], "--variants"),
        (["--checkpoint", "PPO=/nonexistent/run"], "--checkpoint"),
        (["--robust", "1"], "--robust"),
        (["--t-end", "0.0011"], "--t-end: t_end must be an episode of a whole number"),
        (["--t-end", "nan"], "--t-end: t_end must be finite"),
        (["--checkpoint", "PID=/nonexistent/run"], "the name 'PID' is taken"),
        (["--controllers", "LQR", "--checkpoint", "LQR=/nonexistent"], "the name 'LQR' is taken"),
        (["--seed", str(2**70)], "--seed must be in [0, 2**32 - 1]"),  # was an OverflowError
        (["--seed", str(2**32)], "--seed must be in [0, 2**32 - 1]"),  # was the key of --seed 0
        (["--seed", "-1"], "--seed must be in [0, 2**32 - 1]"),
        (["--timing-repeats", "0"], "--timing-repeats must be at least 1"),
        (["--robust", str(2**70)], "lower --robust"),
        (["--checkpoint", "/"], "name it as NAME=PATH"),  # was a walk through /proc (the bound: test_checkpoint)
    ],
)
def test_compare_user_mistakes_exit_2_with_one_line(tmp_path, capsys, argv, flag):
    out = tmp_path / "cmp"
    assert compare.main("compare", ["--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err
    assert not out.exists()


def test_checkpoint_specs_take_an_existing_path_whole_and_split_others_at_the_first_equals(tmp_path, monkeypatch):
    import jax

    from quadsim_jax.agents import checkpoint
    from tests.agents.fixtures import CONFIGS, random_params

    run = tmp_path / "lr=3e-4"  # a folder name holding '='
    params = random_params("apg", jax.random.PRNGKey(0))[1]
    final = checkpoint.save(run / "checkpoint" / "seed0" / "final", 9, params, CONFIGS["apg"])
    monkeypatch.chdir(tmp_path)
    assert compare.split_checkpoint_spec("lr=3e-4") == ("lr=3e-4", "lr=3e-4")  # an existing path, named by itself
    assert compare.split_checkpoint_spec("mine=lr=3e-4") == ("mine", "lr=3e-4")
    assert compare.split_checkpoint_spec("a/b") == ("b", "a/b")
    assert compare.split_checkpoint_spec("=lr=3e-4") == ("lr=3e-4", "lr=3e-4")
    assert set(compare.load_checkpoints(["lr=3e-4", f"mine={run}"])) == {"lr=3e-4", "mine"}
    staging = final.parent / f".{10:012d}.999.tmp"  # a save killed before its rename
    shutil.copytree(final, staging / f"{10:012d}")
    assert set(compare.load_checkpoints([str(run)])) == {"lr=3e-4"}  # the finished step, not the staging one
    for spec in (str(staging), f"half={staging / f'{10:012d}'}"):
        with pytest.raises(compare.UsageError, match="--checkpoint .*staging folder of an unfinished save"):
            compare.load_checkpoints([spec])


def test_zero_policy_step_test_has_closed_form_reward():
    """With no torque the state stays at x0: each step costs e0'Q e0 / normaliser, e0 the paper's error."""
    result = evaluation.evaluate(
        stateless(lambda obs: jnp.zeros(3)),
        variants=("linear-deterministic",),
        env_kwargs={"t_end": 0.5},
        timing_repeats=1,
    )["linear-deterministic"]
    e0 = np.array(PAPER_REFERENCE) - np.array(PAPER_INITIAL_STATE)
    q = np.array([200, 1, 200, 1, 200, 1]) / np.array([np.pi, 35, np.pi, 35, np.pi, 35]) ** 2
    expected = -25 * (e0 @ (q * e0)) / 633.0
    assert float(result.metrics["total_reward"]) == pytest.approx(expected, rel=1e-5)
    assert not bool(result.metrics["rose"]) and float(result.metrics["rise_time"]) == pytest.approx(0.5)


def test_summarize_matches_student_t_interval():
    sample = np.array([1.0, 2.0, 4.0, 7.0])
    mean, half, n = evaluation.summarize({"x": sample})["x"]
    # t_{0.975, 3} = 3.182446305284263
    assert (mean, n) == (3.5, 4)
    assert half == pytest.approx(3.182446305284263 * np.std(sample, ddof=1) / 2.0, rel=1e-9)
    assert evaluation.summarize({"settled": np.array([True, False])})["settled_fraction"][0] == 0.5


def test_bad_variant_raises():
    with pytest.raises(ValueError, match="variant must be one of"):
        evaluation.paper_envs(("linear",))
