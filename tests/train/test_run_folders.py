"""Run folders that never give a wrong answer: one writer, no silent reruns, a killed run resumes to the bit."""

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from quadsim_jax.agents import checkpoint
from tests.train.helpers import APG, REPO
from train import cli, trainers


def _train(argv: list[str]) -> subprocess.CompletedProcess:
    """`python -m train ARGV` in a process of its own: with `python -m train`'s host devices, which a snapshot
    records (this test process has one)."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    return subprocess.run(
        [sys.executable, "-m", "train", *argv], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )


def _final_params(out: pathlib.Path):
    metrics = json.loads((out / "metrics.json").read_text())
    return checkpoint.load(out / metrics["checkpoints"][0]).params


def test_a_rerun_into_a_run_folder_is_refused_unless_asked_to_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    cli.mark_run(out, "ppo")
    (out / "run.json").write_text("{}")
    (out / "metrics.json").write_text("{}")
    assert trainers.main("ppo", ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a finished ppo run; --overwrite replaces it" in err
    (out / "metrics.json").unlink()
    assert trainers.main("apg", ["--out", str(out), "--resume", str(out)]) == 2
    assert "config.json" in capsys.readouterr().err  # an unfinished run without its config cannot go on
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert trainers.main("ppo", ["--out", str(other), "--overwrite"]) == 2
    assert "holds files that are not a run of this package" in capsys.readouterr().err
    assert (other / "notes.txt").read_text() == "mine"
    afile = tmp_path / "afile"
    afile.write_text("")
    assert trainers.main("ppo", ["--out", str(afile)]) == 2
    assert f"--out {afile} is a file" in capsys.readouterr().err
    assert trainers.main("ppo", ["--out", str(afile / "run")]) == 2  # under a file: cannot be created
    assert f"--out {afile / 'run'} cannot be created: Not a directory" in capsys.readouterr().err


def test_a_second_writer_of_a_folder_is_refused_while_the_first_runs(tmp_path, capsys):
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from train import cli; cli.lock_folder(__import__('pathlib').Path({str(out)!r})); "
         "print('locked', flush=True); __import__('time').sleep(120)"],
        cwd=REPO, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert trainers.main("apg", [*APG, "--out", str(out)]) == 2
        last = capsys.readouterr().err.strip().splitlines()[-1]
        assert last.endswith(f"is being written by process {holder.pid}; wait for it or give another --out"), last
        assert not (out / "config.json").exists()
    finally:
        holder.kill()
        holder.wait()
    tiny = ["--num-timesteps", "512", "--num-evals", "3"]
    assert trainers.main("apg", [*APG, *tiny, "--out", str(out)]) == 0  # the kernel freed it
    unlisted = {p.name for p in out.iterdir()} - {p.name for p in cli.run_outputs(out, "apg")} - {cli.LOCK_FILE}
    assert not unlisted, f"--overwrite would leave {unlisted} behind: add them to cli.RUN_OUTPUTS"


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_snapshot_to_the_very_params_of_a_run_never_killed(tmp_path, capsys):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    argv = ["apg", *APG, "--num-evals", "5"]
    assert _train([*argv, "--out", str(whole)]).returncode == 0
    start = str(whole / "checkpoint" / "seed0" / "final")
    for algo, flags_, says in (
        ("apg", ["--hidden-layer-sizes", "16"], "holds networks of other settings"),
        ("sac", [], "--resume must name a sac checkpoint"),
    ):
        assert trainers.main(algo, [*flags_, "--resume", start, "--out", str(tmp_path / algo)]) == 2
        assert says in capsys.readouterr().err
        assert not (tmp_path / algo / "config.json").exists()
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    process = subprocess.Popen(  # compiling afresh: slow enough to be killed between its first snapshot and its end
        [sys.executable, "-m", "train", *argv, "--out", str(killed), "--compilation-cache", ""],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while not list((killed / "snapshots").glob("*.npz")) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (killed / "metrics.json").exists(), "killed before it finished"
    snapshot_file = next((killed / "snapshots").glob("*.npz"))
    assert trainers.main("apg", ["--out", str(killed)]) == 2  # refused: an unfinished run, not silently redone
    resumed = _train([argv[0], "--resume", str(killed)])
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resumed from the snapshot at" in resumed.stdout
    assert not snapshot_file.exists()
    for a, b in zip(jax.tree.leaves(_final_params(whole)), jax.tree.leaves(_final_params(killed)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert trainers.main("apg", ["--resume", str(killed), "--learning-rate", "0.5"]) == 2
    assert "is a finished run" in capsys.readouterr().err
    moved = tmp_path / "moved"
    shutil.move(killed, moved)  # paths inside a run folder are relative: a moved folder still loads
    for a, b in zip(jax.tree.leaves(_final_params(whole)), jax.tree.leaves(_final_params(moved)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    tiny = ["--num-timesteps", "512", "--num-evals", "3"]
    assert trainers.main("apg", [*APG, "--out", str(moved), "--overwrite", *tiny]) == 0
    assert json.loads((moved / "config.json").read_text())["trainer"]["num_timesteps"] == 512
    assert len(list((moved / "checkpoint" / "seed0" / "final").iterdir())) == 1  # the old run's step is gone


def test_resume_refuses_flags_that_would_change_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    cli.mark_run(out, "apg")
    (out / "run.json").write_text("{}")
    from quadsim_jax.agents.configs import RunConfig

    (out / "config.json").write_text(json.dumps(RunConfig.default("apg").to_dict()))
    assert trainers.main("apg", ["--resume", str(out), "--learning-rate", "0.5", "--seed", "3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--learning-rate, --seed would change it" in err
    assert trainers.main("ppo", ["--resume", str(out)]) == 2
    assert "holds a run of apg; continue it with python -m train apg" in capsys.readouterr().err
    assert trainers.main("apg", ["--resume", str(out), "--out", str(tmp_path / "elsewhere")]) == 2
    assert "continues that run in place" in capsys.readouterr().err
