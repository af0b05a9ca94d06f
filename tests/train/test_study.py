"""`python -m train study` end to end on tiny budgets, resumed once, and its user mistakes."""

import json

import jax
import numpy as np
import pytest

from quadsim_jax import make_paper_eval, rollout
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.controllers import lqr
from tests import paper_reference as ref
from tests.train.helpers import PPO
from train import cli, flags, study, study_plan, study_report, study_settings

TINY_PPO = f"ppo={PPO}"


@pytest.mark.slow
def test_tiny_study_writes_its_results_and_resumes(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["--algos", "ppo", "--seeds", "2", "--controllers", "PID,LQR", "--episodes", "3", "--out", str(out)]
    assert study.main("study", [*argv, "--train-args", TINY_PPO]) == 0
    assert capsys.readouterr().out.startswith(f"study of ppo, PID, LQR: results in {out}\n")
    result = json.loads((out / "study.json").read_text())
    assert set(result["agents"]) == {"ppo", "PID", "LQR"}
    ppo, lqr = result["agents"]["ppo"], result["agents"]["LQR"]
    assert ppo["kind"] == "learned" and lqr["kind"] == "classical"
    assert ppo["policy"] == "best" and (out / "ppo" / "evaluation_best.json").is_file()
    assert "ppo best" in (out / "study.md").read_text()
    reward = ppo["paper_test"]["total_reward"]
    assert len(reward["values"]) == 2 and reward["mean"] == pytest.approx(np.mean(reward["values"]))
    assert reward["ci95"][0] <= reward["mean"] <= reward["ci95"][1]
    assert ppo["robust"]["episodes"] == 12 and lqr["robust"]["p_beats_lqr"] == 0.5  # 3 episodes x 4 variants
    assert ppo["train_seconds"] > 0 and lqr["train_seconds"] is None
    assert lqr["paper_test"]["total_reward"]["mean"] == pytest.approx(-0.928, abs=0.01)  # LQR on the paper's test
    assert (out / "study.png").stat().st_size > 0 and "paper PPO" in (out / "study.md").read_text()
    phi, _ = ref.lqr_paper_step()
    rise, overshoot = ref.rise_time(phi), ref.overshoot(phi)
    assert lqr["table3_variant"] == "linear-deterministic"
    assert lqr["table3"]["rise_time"]["mean"] == pytest.approx(rise, abs=2e-3)
    assert lqr["table3"]["overshoot"]["mean"] == pytest.approx(overshoot, abs=0.05)
    report = (out / "study.md").read_text()
    assert "Table 3 as the paper measures it" in report and " / 2 seeds" in report  # the goal row, per seed
    trained = (out / "ppo" / "metrics.json").stat().st_mtime
    assert "paper_test" not in json.loads((out / "ppo" / "metrics.json").read_text())  # evaluated once, by the study
    assert (out / "ppo" / "training_curve.png").is_file() and not (out / "ppo" / "figure2.png").exists()
    for folder, kind in ((out, "study"), (out / "ppo", "ppo")):
        listed = {p.name for p in cli.run_outputs(folder, kind)} | {cli.LOCK_FILE}
        assert cli.run_kind(folder) == kind and {p.name for p in folder.iterdir()} <= listed
    capsys.readouterr()
    assert study.main("study", [*argv, "--train-args", TINY_PPO]) == 0  # resumed: nothing retrains
    assert (out / "ppo" / "metrics.json").stat().st_mtime == trained
    assert "training ppo" in capsys.readouterr().out
    # Resumed with other settings, the cached results would answer another question: refused, nothing changed.
    other_budget = TINY_PPO.replace("20000", "10000")
    for changed, says in (
        ([*argv[:-2], "--episodes", "4", *argv[-2:], "--train-args", TINY_PPO], "evaluated with"),
        ([*argv, "--train-args", other_budget], "ppo training of another config"),
        ([*argv[:3], "3", *argv[4:], "--train-args", TINY_PPO], "ppo training of another config"),
    ):
        assert study.main("study", changed) == 2
        assert says in capsys.readouterr().err
    assert (out / "ppo" / "metrics.json").stat().st_mtime == trained
    # A moved study folder still resumes: its paths are relative. Its evaluations are recomputed from the moved
    # checkpoints, not read from the old place, and give the same figures.
    moved = tmp_path / "moved"
    out.rename(moved)
    for cached in (moved / "ppo").glob("evaluation_*.json"):
        cached.unlink()
    assert study.main("study", [*argv[:-1], str(moved), "--train-args", TINY_PPO]) == 0
    again = json.loads((moved / "study.json").read_text())["agents"]["ppo"]["paper_test"]["total_reward"]
    assert again["values"] == reward["values"]


@pytest.mark.slow
def test_tiny_two_scenario_study_trains_and_evaluates_each_on_its_own_env(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["--algos", "ppo", "--seeds", "2", "--controllers", "LQR", "--episodes", "3", "--out", str(out)]
    argv += ["--scenarios", "lag", "--train-args", TINY_PPO]
    assert study.main("study", argv) == 0
    result = json.loads((out / "study.json").read_text())
    assert list(result["scenarios"]) == ["nominal", "lag"]  # the nominal study always runs, first
    assert result["agents"] == result["scenarios"]["nominal"]["agents"]
    lag = result["scenarios"]["lag"]
    assert set(lag) == {"title", "description", "settings", "structured_controllers", "agents"}
    assert lag["settings"] == {"actuator_tau": 0.03} and lag["structured_controllers"] == []
    assert set(lag["agents"]) == {"ppo", "LQR"}
    trained = json.loads((out / "scenarios" / "lag" / "ppo" / "config.json").read_text())
    cost = RunConfig.default("ppo").to_dict()["env_params"]  # PPO's training cost, kept in every scenario
    assert trained["env_params"] == {**cost, "actuator_tau": 0.03} and trained["env"]["nonlinear"]
    assert json.loads((out / "ppo" / "config.json").read_text())["env_params"] == cost
    # LQR designed on the nominal model, run on the lagged plant: the same episode by hand.
    plant = make_paper_eval(nonlinear=True, actuator_tau=0.03)
    by_hand = float(rollout(plant, lqr(make_paper_eval(nonlinear=True)), jax.random.PRNGKey(0))[0].reward.sum())
    lqr_lag = lag["agents"]["LQR"]
    assert lqr_lag["paper_test"]["total_reward"]["mean"] == pytest.approx(by_hand, rel=1e-5)
    assert lqr_lag["variant"] == "lag" and lqr_lag["robust"]["episodes"] == 3
    assert lqr_lag["robust"]["difference_to_lqr"]["mean"] == 0 and lqr_lag["robust"]["p_beats_lqr"] == 0.5
    ppo = lag["agents"]["ppo"]["robust"]
    assert len(lag["agents"]["ppo"]["paper_test"]["total_reward"]["values"]) == 2
    assert (
        ppo["difference_to_lqr"]["ci95"][0] <= ppo["difference_to_lqr"]["mean"] <= ppo["difference_to_lqr"]["ci95"][1]
    )
    assert ppo["total_reward"]["ci95"][1] <= 0.0
    assert ppo["versus_best_classical"]["agent"] == "LQR"  # the only classical controller here
    assert ppo["versus_best_classical"]["p_beats"] == ppo["p_beats_lqr"]
    report = (out / "study.md").read_text()
    assert "learned wins" in report
    assert "## Scenarios" in report and "### actuator lag (`lag`)" in report and "| actuator lag |" in report
    assert (out / "scenarios.png").stat().st_size > 0
    finished = (out / "scenarios" / "lag" / "ppo" / "metrics.json").stat().st_mtime
    capsys.readouterr()
    assert study.main("study", argv) == 0  # resumed: nothing retrains
    assert (out / "scenarios" / "lag" / "ppo" / "metrics.json").stat().st_mtime == finished


def test_a_learned_win_needs_the_probability_and_a_difference_above_zero():
    def versus(p, low):
        return {"p_beats": p, "difference": {"mean": low + 0.1, "ci95": [low, low + 0.2]}}

    assert study_report.learned_wins(versus(0.95, 0.01))
    assert not study_report.learned_wins(versus(0.85, 0.01)) and not study_report.learned_wins(versus(0.95, -0.01))


def test_a_scenario_study_adds_the_model_based_bound():
    assert study_settings.default_controllers(None) == "PID,LQR,LQG,MPC"
    assert study_settings.default_controllers("lag") == "PID,LQR,LQG,MPC,NMPC"


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--algos", "dqn"], "--algos"),
        (["--controllers", "Bogus"], "--controllers"),
        (["--seeds", "1"], "--seeds"),
        (["--train-args", "sac=--num-timesteps 10"], "--train-args"),
        (["--train-args", "ppo=--num-timesteps abc"], "--num-timesteps"),
        (["--train-args", "ppo=--seeds 1"], "--seeds"),
        (["--train-args", "ppo=--out elsewhere"], "--out"),
        (["--train-args", "ppo=--num-envs 30"], "num_envs"),
        (["--train-args", "ppo"], "must be ALGO=FLAGS"),
        (["--train-args", 'ppo=--num-envs "32'], "No closing quotation"),
        (["--train-args", "ppo=--overwrite"], "--overwrite"),
        (["--algos", "none", "--controllers", "none"], "nothing to study"),
        (["--scenarios", "lag,bogus"], "--scenarios"),
        (["--scenarios", "lag,lag"], "--scenarios"),
        (["--seeds", "100000000"], "needs at least"),  # refused before anything is allocated
        (["--algos", "none", "--controllers", ""], "nothing to study"),  # '' is no controller, not the default
        (["--seed", str(2**32 - 1)], "--seed must be in [0, 2**32 - 5]"),  # seeds seed..seed+4 need their own keys
        (["--seed", "-1"], "--seed must be in [0, 2**32 - 5]"),
        (["--eval-seed", str(2**70)], "--eval-seed must be in [0, 2**32 - 1]"),  # was an OverflowError
        (["--episodes", str(2**70)], "lower --episodes"),  # was a TypeError from XLA after LQR's paper test
        (["--eval-seed", str(2**32)], "--eval-seed must be in [0, 2**32 - 1]"),  # was PRNGKey(0)'s battery
        (["--train-args", "ppo=--help"], "--train-args ppo: -h/--help would print the trainer's help"),
        (["--train-args", "ppo=-h"], "-h/--help"),
        (["--train-args", "ppo=--hel"], "-h/--help"),  # argparse's abbreviation of --help
        (["--train-args", "ppo=--bogus"], "--train-args ppo: unrecognized arguments: --bogus"),
    ],
)
def test_study_user_mistakes_exit_2_with_one_line(tmp_path, capsys, argv, flag):
    out = tmp_path / "study"
    assert study.main("study", ["--algos", "ppo", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and flag in err
    assert not out.exists()


def test_an_empty_controllers_flag_studies_no_classical_controller_and_no_flag_the_defaults(tmp_path, monkeypatch):
    """`--controllers ''` (or 'none') is no classical agent, as for compare (LQR still runs: the P(beats LQR)
    baseline); the flag left out is the defaults."""
    seen = []

    class Reached(Exception):
        pass

    def study_scenario(plan, scenario, folder, clock):
        seen.append(list(plan.settings.controllers))
        raise Reached

    monkeypatch.setattr(study, "study_scenario", study_scenario)
    for index, given in enumerate((["--controllers", ""], ["--controllers", "none"], [])):
        with pytest.raises(Reached):
            study.main("study", ["--algos", "ppo", "--out", str(tmp_path / f"s{index}"), *given])
    assert seen == [[], [], study_settings.CONTROLLER_DEFAULTS.split(",")]


def test_asks_for_help_knows_argparses_abbreviations():
    parser = flags.build_parser("ppo")
    for tokens in (["-h"], ["--help"], ["--he"], ["--num-envs", "32", "--help"]):
        assert study_plan.asks_for_help(parser, tokens), tokens
    for tokens in (["--num-envs", "32"], ["--", "-h"], []):
        assert not study_plan.asks_for_help(parser, tokens), tokens


def test_the_best_checkpoints_are_chosen_only_where_every_seed_kept_one(tmp_path):
    metrics = {"checkpoints": ["f0", "f1"], "best_checkpoints": ["b0", "b1"]}
    run = tmp_path / "ppo"
    assert study_plan.chosen_checkpoints(metrics, "best", run) == ("best", [str(run / "b0"), str(run / "b1")])
    assert study_plan.chosen_checkpoints(metrics, "final", run) == ("final", [str(run / "f0"), str(run / "f1")])
    none_kept = {"checkpoints": ["f0", "/elsewhere/f1"], "best_checkpoints": []}  # evaluations all failed
    assert study_plan.chosen_checkpoints(none_kept, "best", run) == ("final", [str(run / "f0"), "/elsewhere/f1"])


def test_table_3s_goal_takes_rise_settling_and_error_per_seed_and_the_overshoot_on_average():
    row = {"rise_time": 0.2, "settling_time": 0.5, "overshoot": 4.0, "steady_state_error": 0.01, "total_reward": -9.0}
    seeds = [dict(row), {**row, "overshoot": 9.0}, {**row, "rise_time": 0.23}, {**row, "steady_state_error": 0.06}]
    seeds += [{**row, "settling_time": float("nan")}]  # never settled
    table3 = {m: {"values": [seed[m] for seed in seeds]} for m in row}
    assert study_report.meets_table3_goal(table3) == ([True, True, False, False, False], pytest.approx(5.0))
    table3["overshoot"]["values"][0] = 4.5  # the mean goes past 5 %
    assert study_report.meets_table3_goal(table3)[1] == pytest.approx(5.1)
