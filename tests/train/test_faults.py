"""Faults a user meets, injected: nothing of the user's is lost, and each ends in one line, a correct result or a
clean exit that says how to go on."""

import errno
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from quadsim_jax import files
from quadsim_jax.agents import snapshot
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.agents.driver import Snapshot
from quadsim_jax.evaluation import figures
from tests.train.helpers import APG, REPO, one_line
from train import cli, compare, flags, run_evaluation, study, trainer_folders, trainers

PID_TEST = ["--controllers", "PID", "--variants", "linear-deterministic", "--timing-repeats", "1"]


def _tree(folder: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _marked_run(folder: pathlib.Path, kind: str = "apg", finished: bool = False) -> pathlib.Path:
    """A run folder as `python -m train <kind>` leaves it (its config, manifest and, if `finished`, metrics)."""
    folder.mkdir(parents=True)
    cli.mark_run(folder, kind)
    (folder / "config.json").write_text(json.dumps(RunConfig.default(kind).to_dict()))
    (folder / "run.json").write_text("{}")
    if finished:
        (folder / "metrics.json").write_text("{}")
        (folder / "figure2.png").write_bytes(b"the run's figure")
    return folder


def test_overwrite_refuses_a_folder_this_package_did_not_write_and_removes_nothing(tmp_path, capsys):
    project = tmp_path / "proj"
    for name in ("src/model.py", "data/x.csv", "config.json", "run.json", "metrics.json"):
        (project / name).parent.mkdir(parents=True, exist_ok=True)
        (project / name).write_text(f"the user's {name}")
    before = _tree(project)
    assert trainers.main("apg", [*APG, "--out", str(project), "--overwrite"]) == 2
    assert "not a run of this package" in one_line(capsys.readouterr().err)
    assert trainers.main("apg", ["--resume", str(project)]) == 2
    assert "not a run folder this package wrote" in one_line(capsys.readouterr().err)
    assert _tree(project) == before


def test_overwrite_removes_only_what_the_run_wrote(tmp_path):
    run = _marked_run(tmp_path / "run", finished=True)
    (run / "checkpoint" / "seed0").mkdir(parents=True)
    (run / "checkpoint" / "seed0" / "weights").write_bytes(b"w")
    (run / ".metrics.json.123.tmp").write_text("half")
    (run / "notes.md").write_text("the user's notes")
    (run / "analysis").mkdir()
    (run / "analysis" / "plot.py").write_text("mine")
    cli.claim_run_folder(run, "sac", overwrite=True)
    cli.release_locks()
    assert sorted(p.name for p in run.iterdir()) == sorted([cli.MARKER, cli.LOCK_FILE, "notes.md", "analysis"])
    assert (run / "analysis" / "plot.py").read_text() == "mine"
    assert cli.run_kind(run) == "sac"


def test_compare_into_a_training_run_is_refused_and_its_own_folder_needs_overwrite(tmp_path, capsys):
    run = _marked_run(tmp_path / "run", finished=True)
    before = _tree(run)
    assert compare.main("compare", [*PID_TEST, "--out", str(run)]) == 2
    assert "holds a finished apg run; --overwrite replaces it" in one_line(capsys.readouterr().err)
    assert _tree(run) == before
    out = tmp_path / "cmp"
    assert compare.main("compare", [*PID_TEST, "--out", str(out)]) == 0
    assert cli.run_kind(out) == "compare" and (out / "figure2.png").stat().st_size > 0
    assert {p.name for p in out.iterdir()} <= {p.name for p in cli.run_outputs(out, "compare")} | {cli.LOCK_FILE}
    capsys.readouterr()
    assert compare.main("compare", [*PID_TEST, "--out", str(out)]) == 2
    assert "holds a finished compare run; --overwrite replaces it" in one_line(capsys.readouterr().err)
    assert compare.main("compare", [*PID_TEST, "--out", str(out), "--overwrite"]) == 0


def test_sb3_into_a_training_run_is_refused(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from train import sb3_agents

    run = _marked_run(tmp_path / "run", finished=True)
    before = _tree(run)
    argv = ["--algos", "ppo", "--timesteps", "64", "--variants", "linear-deterministic", "--out", str(run)]
    assert sb3_agents.main("sb3", argv) == 2
    assert "holds a finished apg run" in one_line(capsys.readouterr().err)
    assert sb3_agents.main("sb3", [*argv, "--eval-only"]) == 2
    assert "holds a finished apg run" in one_line(capsys.readouterr().err)
    assert _tree(run) == before


def test_a_study_into_a_training_run_or_a_foreign_folder_is_refused(tmp_path, capsys):
    run = _marked_run(tmp_path / "run", finished=True)
    argv = ["--algos", "", "--controllers", "LQR", "--episodes", "2"]
    assert study.main("study", [*argv, "--out", str(run)]) == 2
    assert "holds a finished apg run; give another --out" in one_line(capsys.readouterr().err)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "paper.tex").write_text("mine")
    assert study.main("study", [*argv, "--out", str(foreign)]) == 2
    assert "not a run of this package" in one_line(capsys.readouterr().err)
    assert (foreign / "paper.tex").read_text() == "mine"


@pytest.mark.parametrize(
    "cache, says",
    [({}, "a JSON object of paper"), ({"paper": [], "robust": [], "responses": [], "time": []}, "lists of one")],
)
def test_a_study_cache_of_the_wrong_structure_is_refused_inone_line(tmp_path, capsys, cache, says):
    out = tmp_path / "study"
    (out / "classical").mkdir(parents=True)
    cli.mark_run(out, "study")
    (out / "classical" / "LQR.json").write_text(json.dumps(cache))
    assert study.main("study", ["--algos", "", "--controllers", "LQR", "--episodes", "2", "--out", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert str(out / "classical" / "LQR.json") in line and says in line and "delete it to recompute it" in line


@pytest.mark.parametrize(
    "edit, field",
    [
        ({"trainer": None}, "trainer"),
        ({"trainer": [1]}, "trainer"),
        ({"trainer": {"num_envs": "256"}}, "num_envs"),
        ({"trainer": {"num_envs": 256.0}}, "num_envs"),
        ({"trainer": {"learning_rate": -1}}, "learning_rate"),
        ({"run": {"seed": 1.5}}, "seed"),
        ({"trainer": {"deterministic_eval": "no"}}, "deterministic_eval"),
    ],
)
def test_an_edited_config_on_resume_is_refused_naming_the_field(tmp_path, capsys, edit, field):
    run = _marked_run(tmp_path / "run")
    config = RunConfig.default("apg").to_dict()
    for section, value in edit.items():
        config[section] = {**config[section], **value} if isinstance(value, dict) else value
    (run / "config.json").write_text(json.dumps(config))
    before = _tree(run)
    assert trainers.main("apg", ["--resume", str(run)]) == 2
    line = one_line(capsys.readouterr().err)
    assert field in line and "config.json" in line and "run_config.json" in line, line
    assert "delete it" not in line
    assert _tree(run) == before


def test_a_config_json_that_is_not_json_names_how_to_restore_it(tmp_path, capsys):
    run = _marked_run(tmp_path / "run")
    (run / "config.json").write_text("[1, 2")
    assert trainers.main("apg", ["--resume", str(run)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "is not readable JSON" in line and "run_config.json" in line and "delete it" not in line


def test_a_resumed_run_may_change_its_evaluation_but_not_its_training(tmp_path):
    run = _marked_run(tmp_path / "run")
    options = flags.RunOptions(None, str(run), "", 1)
    config = RunConfig.default("apg").replace(run={"eval_episodes": 4})
    stored, resumed = trainer_folders.continuing("apg", config, options, {"eval_episodes"})
    assert stored.run.eval_episodes == 4 and resumed.out == str(run)
    assert stored.replace(run={"eval_episodes": 0}) == RunConfig.default("apg")
    changed = config.replace(trainer={"learning_rate": 0.5})
    with pytest.raises(cli.UsageError, match="--learning-rate would change it"):
        trainer_folders.continuing("apg", changed, options, {"eval_episodes", "learning_rate"})


@pytest.mark.parametrize(
    "command, argv, flag",
    [
        ("apg", [*APG, "--eval-episodes", "2000000"], "--eval-episodes"),
        ("apg", [*APG, "--seeds", "4000000"], "--seeds"),
        ("compare", [*PID_TEST, "--robust", "2000000"], "--robust"),
        ("study", ["--algos", "apg", "--controllers", "LQR", "--episodes", "2000000"], "--episodes"),
    ],
)
def test_an_evaluation_that_cannot_fit_is_refused_before_anything_trains(tmp_path, capsys, command, argv, flag):
    out = tmp_path / "out"
    main = {"apg": trainers.main, "compare": compare.main, "study": study.main}[command]
    assert main(command, [*argv, "--out", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "GiB" in line and flag in line, line
    assert not out.exists()


def test_a_budget_rounded_by_more_than_a_few_percent_is_refused_naming_both_numbers(tmp_path, capsys):
    argv = ["--num-evals", "100000", "--num-timesteps", "20000", "--out", str(tmp_path / "run")]
    assert trainers.main("ppo", argv) == 2
    line = one_line(capsys.readouterr().err)
    assert "num_timesteps 20,000 would train 2,047,979,520 env steps" in line
    assert not (tmp_path / "run").exists()


def test_an_edited_snapshot_is_refused(tmp_path):
    path = tmp_path / "seeds-0-0.npz"
    state = Snapshot(2, [np.arange(3.0)], [np.ones(2)], [-1.0], [100], [{"env_steps": 100}])
    snapshot.save(path, state, {"seeds": [0]})
    assert snapshot.load(path, {"seeds": [0]}).epochs == 2
    with np.load(path) as stored:
        entries = {name: stored[name] for name in stored.files}
    meta = json.loads(str(entries["meta"]))
    entries["meta"] = np.asarray(json.dumps({**meta, "epochs": 3}))
    with open(path, "wb") as file:
        np.savez(file, **entries)
    with pytest.raises(ValueError, match="does not match its checksum"):
        snapshot.load(path, {"seeds": [0]})


def test_a_failed_write_leaves_the_old_file_or_none_and_no_temporary(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    def full_disk(self, path, **kwargs):
        pathlib.Path(path).write_bytes(b"\x89PNG")  # part of a file, then the disk is full
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(Figure, "savefig", full_disk)
    with pytest.raises(OSError):
        figures.save(Figure(), tmp_path / "step_response.png")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept.json").write_text("old")
    with pytest.raises(OSError), files.atomic_path(tmp_path / "kept.json") as temporary:
        temporary.write_text("new, then")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert [p.name for p in tmp_path.iterdir()] == ["kept.json"] and (tmp_path / "kept.json").read_text() == "old"


def test_a_full_disk_ends_in_one_line_and_leaves_no_partial_file(tmp_path, capsys):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"no tmpfs here ({mounted.stderr.decode().strip()})")
    try:
        assert compare.main("compare", [*PID_TEST, "--out", str(disk / "cmp")]) == 1
        line = one_line(capsys.readouterr().err)
        assert "No space left on device" in line and "run the command again" in line, line
        written = [p for p in (disk / "cmp").rglob("*") if p.is_file()]
        assert not [p for p in written if files.is_temporary(p)], written
        assert all(p.stat().st_size > 0 for p in written if p.suffix in (".png", ".gif", ".md", ".csv")), written
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_ctrl_c_ends_in_one_line_naming_the_resume_command(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    process = subprocess.Popen(
        [sys.executable, "-m", "train", "apg", *APG, "--out", str(out), "--compilation-cache", ""],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line or "compiling" in line:  # the end of its output: it stopped by itself
            break
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=300)
    assert process.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert err.strip().splitlines()[-1] == (
        f"error: interrupted; python -m train apg --resume {out} goes on from its last snapshot"
    )


def _interrupted(argv):
    raise KeyboardInterrupt


def test_run_main_turns_each_failure_into_one_line_saying_how_to_go_on(capsys):
    advice = "python -m train sac --resume runs/x goes on from its last snapshot"

    def failing(error):
        def main(argv):
            cli.set_resume_advice(advice)
            raise error

        return main

    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "runs/x/figure2.png")
    memory = RuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 31 GB\n(more lines)")
    for error, status, says in (
        (full, 1, "error: No space left on device (runs/x/figure2.png); "),
        (KeyboardInterrupt(), 130, "error: interrupted; "),
        (memory, 1, "error: out of memory (RESOURCE_EXHAUSTED: Out of memory allocating 31 GB); "),
    ):
        assert cli.run_main(failing(error), []) == status
        assert one_line(capsys.readouterr().err) == says + advice
    assert cli.run_main(_interrupted, []) == 130
    assert one_line(capsys.readouterr().err) == f"error: interrupted; {cli.RERUN_ADVICE}"  # not the last command's
    with pytest.raises(RuntimeError, match="a bug"):
        cli.run_main(failing(RuntimeError("a bug")), [])


@pytest.mark.slow
def test_a_run_whose_evaluation_failed_is_finished_by_a_resume_with_another_evaluation(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    evaluate = run_evaluation.evaluate_checkpoints

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "metrics.md"))

    monkeypatch.setattr(run_evaluation, "evaluate_checkpoints", full_disk)
    tiny = [*APG, "--num-timesteps", "512", "--num-evals", "3", "--eval-episodes", "0"]
    assert trainers.main("apg", [*tiny, "--out", str(out)]) == 1
    line = one_line(capsys.readouterr().err)
    assert line.endswith(f"; python -m train apg --resume {out} goes on from its last snapshot"), line
    assert not (out / "metrics.json").exists() and list((out / "snapshots").glob("*.npz"))
    monkeypatch.setattr(run_evaluation, "evaluate_checkpoints", evaluate)
    assert trainers.main("apg", ["--resume", str(out), "--eval-episodes", "4"]) == 0
    assert "resumed from the snapshot at 512 steps" in capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["robust_test"]["linear-deterministic"]["values"]["total_reward"]) == 4
    assert json.loads((out / "config.json").read_text())["run"]["eval_episodes"] == 4
