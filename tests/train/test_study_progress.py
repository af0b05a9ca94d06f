"""The study's estimate of the time left: from every remaining task's budget at the rates timed so far."""

import pytest

from quadsim_jax.agents.configs import ALGORITHMS, RunConfig
from train import study_plan, study_progress, study_settings
from train.study_progress import EVALUATION, PRIOR_STEPS_PER_SECOND, Clock, Task, seconds_left


class FakeTime:
    """A clock that moves only when told."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_every_algorithm_has_a_prior_rate():
    assert set(ALGORITHMS) <= set(PRIOR_STEPS_PER_SECOND)


def test_a_timed_algorithm_runs_at_its_rate_and_an_untimed_one_at_its_prior_scaled_by_the_machine():
    measured = {EVALUATION: (2.0, 30.0), "ppo": (1_000_000.0, 5.0)}  # PPO at twice its prior rate
    tasks = [Task("ppo", 400_000.0), Task("sac", 34_000.0), Task(EVALUATION), Task(EVALUATION, cached=True)]
    speed = 200_000.0 / PRIOR_STEPS_PER_SECOND["ppo"]
    expected = 2.0 + 34_000.0 / (PRIOR_STEPS_PER_SECOND["sac"] * speed) + 15.0
    assert seconds_left(tasks, measured) == pytest.approx(expected)
    assert seconds_left([Task("sac", PRIOR_STEPS_PER_SECOND["sac"])], {}) == pytest.approx(1.0)  # the prior itself
    assert seconds_left([Task(EVALUATION)], {}) == study_progress.PRIOR_EVALUATION_SECONDS


def test_the_estimate_counts_sacs_larger_budget_where_the_mean_task_time_would_not(capsys):
    time = FakeTime()
    ppo, sac = 2_048_000 * 5, 1_500_032 * 5
    tasks = [Task(EVALUATION), Task("ppo", ppo), Task(EVALUATION), Task("sac", sac), Task(EVALUATION)]
    clock = Clock(tasks, now=time)
    clock.say("evaluating LQR")
    assert capsys.readouterr().out == "[study 0/5, 0 s] evaluating LQR\n"  # nothing timed: no estimate
    for seconds in (10.0, ppo / PRIOR_STEPS_PER_SECOND["ppo"], 10.0):  # PPO at its prior rate
        time.now += seconds
        clock.tick()
    sac_seconds = sac / PRIOR_STEPS_PER_SECOND["sac"]
    assert clock.seconds_left() == pytest.approx(sac_seconds + 10.0)
    mean_task = time.now / 3 * 2  # the old estimate: the mean time of a task done, for each left
    assert clock.seconds_left() > 2 * mean_task
    clock.say("training sac")
    assert capsys.readouterr().out == f"[study 3/5, {time.now:.0f} s, ~{sac_seconds + 10:.0f} s left] training sac\n"


def test_a_cached_task_is_counted_done_but_times_nothing():
    time = FakeTime()
    clock = Clock([Task("ppo", 1000.0, cached=True), Task("ppo", 1000.0)], now=time)
    time.now = 0.5
    clock.tick()
    assert clock.done == 1 and clock.measured == {}
    assert clock.seconds_left() == pytest.approx(1000.0 / PRIOR_STEPS_PER_SECOND["ppo"])
    time.now = 10.5
    clock.tick()
    assert clock.measured == {"ppo": (1000.0, 10.0)} and clock.seconds_left() == 0


def test_the_plan_lists_each_scenarios_batteries_and_trainings_in_the_order_they_run(tmp_path):
    argv = ["--algos", "ppo,sac", "--controllers", "PID", "--scenarios", "lag", "--seeds", "3", "--episodes", "2"]
    settings = study_settings.StudySettings.from_args("study", study_settings.build_parser().parse_args(argv), argv)
    plan = study_plan.Plan.of(settings)
    (tmp_path / "classical").mkdir()
    (tmp_path / "classical" / "LQR.json").write_text("{}")  # a battery of an earlier run
    tasks = plan.tasks(tmp_path)
    steps = {algo: RunConfig.default(algo).trainer.total_steps * 3 for algo in ("ppo", "sac")}
    nominal = [Task(EVALUATION, cached=True), Task(EVALUATION)]
    nominal += [Task("ppo", steps["ppo"]), Task(EVALUATION), Task("sac", steps["sac"]), Task(EVALUATION)]
    lag = [Task(EVALUATION), *nominal[1:]]
    assert tasks == nominal + lag
    assert plan.tasks(tmp_path, evaluates=False) == [Task("ppo", steps["ppo"]), Task("sac", steps["sac"])] * 2
