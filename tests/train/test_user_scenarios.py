"""A user's own scenario, in a module of their own, runs in the study without editing the package."""

import json
import sys
import textwrap

import pytest

from quadsim_jax import scenarios
from train import study

USER_MODULE = """
from quadsim_jax.scenarios import Scenario

GUSTY = Scenario("gusty", "gusty", "three times the paper's process noise", {"stochastic": True,
                 "process_noise_var": [3e-4, 3e-2, 3e-4, 3e-2, 3e-4, 3e-2]})
SLOW_MOTORS = Scenario("slow-motors", "slow motors", "a 60 ms actuator lag", {"actuator_tau": 0.06})
NOT_A_SCENARIO = {"actuator_tau": 0.06}
BAD_SETTINGS = Scenario("bad", "bad", "an unknown setting", {"wind": 3.0})
"""


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """`my_scenarios`, importable as a user's module on the path."""
    (tmp_path / "my_scenarios.py").write_text(textwrap.dedent(USER_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_scenarios"
    sys.modules.pop("my_scenarios", None)
    for name in ("gusty", "slow-motors"):
        scenarios._REGISTERED.pop(name, None)


def test_a_module_name_imports_and_registers_the_users_scenario(user_module):
    (gusty,) = scenarios.select([f"{user_module}:GUSTY"])
    assert gusty.name == "gusty" and gusty.stochastic and scenarios.get("gusty") is gusty
    assert scenarios.select("all")[-1] is gusty  # registered: "all" runs it too
    for spec, says in (
        (f"{user_module}:NOT_A_SCENARIO", "must be a quadsim_jax.scenarios.Scenario"),
        (f"{user_module}:MISSING", "has no 'MISSING'"),
        ("no_such_module:GUSTY", "no module 'no_such_module'"),
        (f"{user_module}:BAD_SETTINGS", "its settings are not the env's"),
        ("gust", "or module:NAME of a Scenario of your own"),
    ):
        with pytest.raises(ValueError, match=says):
            scenarios.get(spec)
    with pytest.raises(ValueError, match="is taken"):
        scenarios.register(scenarios.Scenario("lag", "mine", "another lag", {"actuator_tau": 0.1}))
    with pytest.raises(ValueError, match="a folder's name"):
        scenarios.register(scenarios.Scenario("../up", "up", "", {}))
    with pytest.raises(ValueError, match="at most once"):
        scenarios.select([f"{user_module}:GUSTY", "gusty"])


def test_the_study_runs_a_users_scenario_named_on_the_command_line(tmp_path, user_module, capsys):
    out = tmp_path / "study"
    argv = ["--algos", "", "--controllers", "LQR", "--episodes", "2", "--scenarios", f"{user_module}:SLOW_MOTORS"]
    assert study.main("study", [*argv, "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"study of LQR: results in {out}\n")  # the folder comes first
    result = json.loads((out / "study.json").read_text())
    entry = result["scenarios"]["slow-motors"]
    assert entry["settings"] == {"actuator_tau": 0.06} and entry["title"] == "slow motors"
    assert (out / "scenarios" / "slow-motors" / "classical" / "LQR.json").is_file()
    nominal = result["agents"]["LQR"]["paper_test"]["total_reward"]["mean"]
    lagged = entry["agents"]["LQR"]["paper_test"]["total_reward"]["mean"]
    assert lagged < nominal  # LQR, designed on the nominal model, loses to a lag it does not know
    assert "slow motors" in (out / "study.md").read_text()
    assert study.main("study", ["--scenarios", "my_scenarios:MISSING", "--out", str(tmp_path / "x")]) == 2
    assert "has no 'MISSING'" in capsys.readouterr().err
