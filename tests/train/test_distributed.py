"""Seeds over two local processes of a `jax.distributed` run, against one process training the same seeds."""

import csv
import json
import os
import pathlib
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.train.helpers import PPO, REPO
from train import study, trainers

# One learned algorithm: SAC and APG share PPO's path (`quadsim_jax.agents.driver`, `train.trainers`).
STUDY = ["study", "--algos", "ppo", "--seeds", "3", "--controllers", "LQR", "--episodes", "2", "--train-args"]
STUDY += [f"ppo={PPO}", "--scenarios", "delay"]  # a scenario's trainings split over the processes too


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _environment() -> dict[str, str]:
    """This environment without XLA or JAX settings, but for the CPU and the test run's compilation cache."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XLA_FLAGS", "JAX_"))}
    cache = {k: v for k, v in os.environ.items() if k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    return {**env, **cache, "JAX_PLATFORMS": "cpu"}


def _run(argv: list[str], out: pathlib.Path, processes: int) -> list[str]:
    """`python -m train ARGV --out OUT` as `processes` processes of one run; their console outputs."""
    env = _environment()
    command = [sys.executable, "-m", "train", *argv, "--out", str(out)]
    if processes > 1:
        command += ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", str(processes)]
    logs = [out.parent / f"{out.name}-process{i}.log" for i in range(processes)]
    runs = []
    for i, log in enumerate(logs):  # to files: a full pipe would block a process the others wait for
        with open(log, "w") as f:
            extra = ["--process-id", str(i)] if processes > 1 else []
            runs.append(subprocess.Popen(command + extra, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT))
    codes = [run.wait(timeout=900) for run in runs]
    outputs = [log.read_text() for log in logs]
    for code, output in zip(codes, outputs):
        assert code == 0, output[-3000:]
    return outputs


def _files(folder: pathlib.Path) -> set[str]:
    """The files under `folder`; TensorBoard's event files (named by time and host) and orbax's data files (by
    content hash) by their folders only."""
    names = {p.relative_to(folder) for p in folder.rglob("*") if p.is_file()}
    return {str(p.parent if p.name.startswith("events.out.") or p.parent.name == "d" else p) for p in names}


@pytest.mark.slow
def test_two_processes_train_every_seed_once_as_one_process_does(tmp_path):
    """A study of PPO, 3 seeds, nominal and one scenario, over 2 processes (seeds 0 and 2 on process 0, seed 1 on
    process 1).

    Process 0 alone writes, and what it writes covers every seed once: the same files as a one-process run,
    every seed's checkpoints, a log row per seed and evaluation, study.json with three values per agent.

    Per seed the numbers agree with the one-process run. Each trainer vmaps the seeds of a process in one
    program, 3 at once in one process but 2 and 1 here: before any update a seed's validation rewards agree to
    rounding (each seed has its own keys however the seeds are batched), but XLA vectorises a batch of 3
    differently from 2 or 1, so the float32 arithmetic of the updates differs in its last bits and training
    carries that into the policy (seed 1 alone in a one-process run gives process 1's numbers bit for bit). Two
    tiny updates move the paper-test rewards by a few percent; 10 % allows for that while the seeds
    themselves differ by factors (-0.97, -20, -5.5).
    """
    two, one = tmp_path / "two", tmp_path / "one"
    outputs = _run(STUDY, two, processes=2)
    assert "process 1 of 2: seeds 1" in outputs[1] and "process 0 evaluates" in outputs[1]
    _run(STUDY, one, processes=1)
    assert _files(two) == _files(one)
    metrics = json.loads((two / "ppo" / "metrics.json").read_text())
    for kind in ("checkpoints", "best_checkpoints"):
        assert [pathlib.Path(c).parts[-3] for c in metrics[kind]] == ["seed0", "seed1", "seed2"]
    assert metrics["train_process"] == [0, 1, 0]
    with open(two / "ppo" / "training_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted(int(r["seed"]) for r in rows) == [0, 0, 1, 1, 2, 2]  # 2 evaluations per seed, once each
    reference = json.loads((one / "ppo" / "metrics.json").read_text())
    first = [[seed[0]["eval_mean"] for seed in m["progress"]] for m in (metrics, reference)]
    np.testing.assert_allclose(*first, rtol=1e-6)  # before training: each seed its own keys
    result = json.loads((two / "study.json").read_text())["agents"]
    reference = json.loads((one / "study.json").read_text())["agents"]
    assert set(result) == set(reference) == {"ppo", "LQR"}
    values = result["ppo"]["paper_test"]["total_reward"]["values"]
    assert len(values) == 3 and len(set(values)) == 3
    np.testing.assert_allclose(values, reference["ppo"]["paper_test"]["total_reward"]["values"], rtol=0.1)
    assert result["LQR"]["robust"] == reference["LQR"]["robust"]
    delay = json.loads((two / "study.json").read_text())["scenarios"]["delay"]["agents"]
    assert json.loads((two / "scenarios" / "delay" / "ppo" / "metrics.json").read_text())["train_process"] == [0, 1, 0]
    assert len(set(delay["ppo"]["paper_test"]["total_reward"]["values"])) == 3


def test_the_flags_are_in_the_help_and_bad_ones_exit_2(capsys):
    for main, command in ((trainers.main, "ppo"), (study.main, "study")):
        with pytest.raises(SystemExit):
            main(command, ["--help"])
        text = capsys.readouterr().out
        assert all(flag in text for flag in ("--coordinator", "--num-processes", "--process-id", "jax.distributed"))
    assert trainers.main("ppo", ["--num-processes", "2", "--process-id", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--process-id" in err


def _start(argv: list[str], index: int, log: pathlib.Path) -> subprocess.Popen:
    env = _environment()
    with open(log, "w") as f:
        return subprocess.Popen(
            [sys.executable, "-m", "train", *argv, "--process-id", str(index)],
            cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT,
        )  # fmt: skip


@pytest.mark.parametrize("index, says", [(0, "process(es) 1 of 2 did not start within 3 s"), (1, "process 0 did not")])
def test_a_missing_process_is_named_in_one_line_within_the_startup_timeout(tmp_path, index, says):
    address = f"127.0.0.1:{_free_port()}"
    argv = ["apg", "--coordinator", address, "--num-processes", "2", "--startup-timeout", "3"]
    process = _start([*argv, "--out", str(tmp_path / "run")], index, tmp_path / "log")
    assert process.wait(timeout=120) == 1
    lines = (tmp_path / "log").read_text().strip().splitlines()
    assert lines[-1].startswith(f"error: --coordinator {address}: ") and says in lines[-1], lines[-5:]
    assert not any("Check failure stack trace" in line for line in lines)


@pytest.mark.slow
def test_a_dead_peer_is_reported_in_one_line_and_a_rerun_resumes_every_seed(tmp_path):
    out = tmp_path / "run"
    budget = PPO.replace("--num-evals 2", "--num-evals 4").replace("20000", "23040")  # whole updates
    argv = ["ppo", *budget.split(), "--seeds", "2", "--out", str(out)]
    argv += ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", "2"]
    logs = [tmp_path / f"process{i}.log" for i in range(2)]
    processes = [_start(argv, i, log) for i, log in enumerate(logs)]
    peer = out / "snapshots" / "seeds-1-1.npz"  # process 1's seed, after its first epoch
    deadline = time.monotonic() + 600
    while not peer.exists() and processes[1].poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    processes[1].kill()
    assert processes[0].wait(timeout=600) == 1, logs[0].read_text()[-3000:]
    last = logs[0].read_text().strip().splitlines()[-1]
    assert last.startswith("error: process 1 of 2 stopped before sending its results"), last
    assert (out / "snapshots" / "seeds-0-0.npz").exists() and peer.exists()  # every seed kept
    argv[argv.index("--coordinator") + 1] = f"127.0.0.1:{_free_port()}"
    again = [_start([*argv, "--resume", str(out)], i, tmp_path / f"again{i}.log") for i in range(2)]
    assert [p.wait(timeout=600) for p in again] == [0, 0], (tmp_path / "again0.log").read_text()[-3000:]
    assert "resumed from the snapshot at" in (tmp_path / "again0.log").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["checkpoints"]) == 2 and metrics["train_process"] == [0, 1]
