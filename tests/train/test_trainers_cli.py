"""Training through the CLI: PPO learns, every command runs end to end, and two host devices work."""

import csv
import json
import math
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from quadsim_jax import make_paper_eval, make_params, rollout, stateless
from quadsim_jax.agents import checkpoint, ppo
from quadsim_jax.agents.configs import ALGORITHMS, RunConfig
from tests.train.helpers import REPO, scalars
from train import flags, study_report, trainers

TINY = ["--num-envs", "32", "--num-evals", "2"]


def _paper_reward(out: pathlib.Path) -> float:
    metrics = json.loads((out / "metrics.json").read_text())
    return metrics["paper_test"]["linear-deterministic"]["summary"]["total_reward"]["mean"]


def _zero_torque_reward() -> float:
    """Closed form: with no torque the paper's test holds x0, so each of its 250 steps costs e'Qe / sum(c)."""
    params = make_params()
    error = np.array([1.0 - np.pi / 4, 0.0, 1.0, 0.0, 1.0, 0.0])
    q = np.array([200.0, 1.0, 200.0, 1.0, 200.0, 1.0]) / np.array([np.pi, 35.0] * 3) ** 2
    assert np.allclose(q, np.asarray(params.q_matrix_diag), rtol=1e-6)
    return -250 * float(error**2 @ q) / (603.0 + 30.0)


def _random_policy_reward() -> float:
    """Mean total reward of uniform random actions on the paper's test over 32 episodes."""
    env = make_paper_eval()

    def episode(key):
        k_run, k_act = jax.random.split(key)
        policy = stateless(lambda obs: jnp.zeros(3))
        policy = policy._replace(
            init=lambda k: k_act,
            apply=lambda k, obs: (jax.random.uniform(k, (3,), minval=-1.0, maxval=1.0), jax.random.split(k)[0]),
        )
        return rollout(env, policy, k_run)[0].total_reward

    return float(jnp.mean(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), 32))))


@pytest.mark.slow
def test_short_ppo_run_learns(tmp_path):
    """300 k steps of PPO (brax rounds up to 409 600) must at least halve the cost of doing nothing, beat random
    actions by as much and beat the paper's PPO (Table 3: -1.340, after 2 M steps). The defaults score about -0.95
    there (benchmarks/RESULTS.md); the test runs seed 0.

    Doing nothing costs about -16.4 on the paper's test (closed form); random actions do no better. A
    controller that reaches the reference in about a second (the yaw axis needs ~0.7 s at full torque) scores
    near -1; halving the do-nothing cost is far above chance and reachable early in training.
    """
    zero, random = _zero_torque_reward(), _random_policy_reward()
    assert zero == pytest.approx(-16.4, abs=0.1)
    out = tmp_path / "run"
    assert trainers.main("ppo", ["--num-timesteps", "300000", "--num-evals", "2", "--out", str(out)]) == 0
    learned, paper_ppo = _paper_reward(out), study_report.PAPER_TABLE3["PPO"][-1]  # its total reward, -1.340
    assert learned > 0.5 * zero and learned > 0.5 * random and learned > paper_ppo, (learned, zero, random)


def _check_run_folder(out: pathlib.Path, algo: str, trainer: dict) -> None:
    names = ("config.json", "run.json", "metrics.json", "metrics.md", "metrics.csv", "training_log.csv")
    for name in (*names, "training_curve.png", "step_response.png", "figure2.png", "attitude.gif"):
        assert (out / name).is_file(), name
    # config.json is the library's default tree with the flags' fields changed, and so is every checkpoint's.
    config = json.loads((out / "config.json").read_text())
    assert config == RunConfig.default(algo).replace(trainer={"num_envs": 32, "num_evals": 2, **trainer}).to_dict()
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["paper_test"]) == {
        "linear-deterministic",
        "linear-stochastic",
        "nonlinear-deterministic",
        "nonlinear-stochastic",
    }
    assert not pathlib.Path(metrics["checkpoints"][0]).is_absolute()  # a copied or moved folder still works
    assert not (out / "snapshots").exists()  # removed once the results are written
    assert checkpoint.load(out / metrics["checkpoints"][0]).config.to_dict() == config
    policy = checkpoint.load_policy(out / metrics["checkpoints"][0])
    trajectory, _ = jax.jit(lambda k: rollout(make_paper_eval(), policy, k))(jax.random.PRNGKey(0))
    rewards = np.asarray(trajectory.reward)
    terminated = np.asarray(trajectory.terminated)
    end = int(np.argmax(terminated)) + 1 if terminated.any() else rewards.size
    assert _paper_reward(out) == pytest.approx(float(np.sum(rewards[:end])), rel=1e-4)
    # One log row per progress report, the validation battery's size and CI in every row.
    with open(out / "training_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(metrics["progress"][0]) == config["trainer"]["num_evals"]
    assert all(int(r["eval_episodes"]) == config["trainer"]["num_eval_envs"] for r in rows)
    assert all(math.isfinite(float(r["eval_ci95"])) for r in rows)
    assert any(k.startswith("training/") for k in rows[0]) or any(k.startswith("training/") for k in rows[-1])
    events = list((out / "tensorboard").rglob("events.out.tfevents.*"))
    assert events and set(scalars(events[0].parent)) >= {"eval_mean", "eval_ci95"}
    assert Image.open(out / "attitude.gif").n_frames >= 10
    assert metrics["best_checkpoints"] and "paper_test_best" in metrics
    assert checkpoint.resolve(out).parent.name == "final"  # a run folder resolves to its final checkpoint
    # The params the paper's test was compiled for during training are those the checkpoints load as.
    folders = [out / path for path in metrics["checkpoints"] + metrics["best_checkpoints"]]
    _, like = checkpoint.population_like(RunConfig.from_dict(config), len(folders))
    _, loaded = checkpoint.load_population(folders)
    assert jax.tree.structure(like) == jax.tree.structure(loaded)
    assert [(np.shape(x), x.dtype) for x in jax.tree.leaves(like)] == [
        (np.shape(x), x.dtype) for x in jax.tree.leaves(loaded)
    ]


BUDGETS = {
    "ppo": {"num_timesteps": 20000, "batch_size": 32, "num_minibatches": 4},
    "sac": {"num_timesteps": 4000, "min_replay_size": 256, "grad_updates_per_step": 1},
    "apg": {"num_timesteps": 4000, "horizon_length": 8},
}


def _flags(fields: dict) -> list[str]:
    return [text for name, value in fields.items() for text in ("--" + name.replace("_", "-"), str(value))]


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_the_cli_with_no_flags_runs_the_library_default_config(algo):
    parsed = flags.build_parser(algo).parse_args([])
    assert flags.run_config(algo, parsed) == RunConfig.default(algo)
    assert RunConfig.from_dict(RunConfig.default(algo).to_dict()) == RunConfig.default(algo)


def test_a_cost_flag_replaces_only_its_own_coefficients_of_apgs_training_cost():
    parsed = flags.build_parser("apg").parse_args(["--r-coeffs", "2", "2", "10"])
    costs = flags.run_config("apg", parsed).env_params
    assert costs == {"q_coeffs": (200, 50, 200, 50, 200, 1), "r_coeffs": (2, 2, 10)}


@pytest.mark.slow
@pytest.mark.parametrize("algo", ALGORITHMS)
def test_cli_end_to_end_tiny_budget(tmp_path, algo):
    out = tmp_path / algo
    assert trainers.main(algo, TINY + _flags(BUDGETS[algo]) + ["--out", str(out)]) == 0
    _check_run_folder(out, algo, BUDGETS[algo])
    if algo == "ppo":  # the library, given the run's config.json, trains the very same policy
        config = RunConfig.from_dict(json.loads((out / "config.json").read_text()))
        final = checkpoint.load(out / json.loads((out / "metrics.json").read_text())["checkpoints"][0]).params
        library = ppo.train(config).params[0]
        for a, b in zip(jax.tree.leaves(final), jax.tree.leaves(library), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_resume_from_checkpoint_and_seeds(tmp_path):
    first = tmp_path / "first"
    budget = TINY + ["--num-timesteps", "20000", "--batch-size", "32", "--num-minibatches", "4"]
    assert trainers.main("ppo", budget + ["--out", str(first), "--seeds", "2"]) == 0
    metrics = json.loads((first / "metrics.json").read_text())
    assert len(metrics["checkpoints"]) == 2
    summary = metrics["paper_test"]["linear-deterministic"]["summary"]["total_reward"]
    values = metrics["paper_test"]["linear-deterministic"]["values"]["total_reward"]
    assert summary["n"] == 2 and summary["mean"] == pytest.approx(np.mean(values), rel=1e-6)
    from scipy import stats

    half = stats.t.ppf(0.975, 1) * np.std(values, ddof=1) / np.sqrt(2)
    assert summary["ci95"] == pytest.approx(half, rel=1e-6)
    second = tmp_path / "second"
    start = str(first / metrics["checkpoints"][0])
    assert trainers.main("ppo", budget + ["--out", str(second), "--resume", start]) == 0
    assert json.loads((second / "run.json").read_text())["resume"] == start


def test_help_lists_hyperparameters_and_env_settings(capsys):
    with pytest.raises(SystemExit):
        trainers.main("ppo", ["--help"])
    text = capsys.readouterr().out
    for flag in (
        "--num-timesteps",
        "--unroll-length",
        "--entropy-cost",
        "--seeds",
        "--resume",
        "--nonlinear",
        "--t-end",
    ):
        assert flag in text


def test_bad_settings_are_rejected(capsys):
    assert trainers.main("ppo", ["--num-envs", "30"]) == 2
    assert "batch_size * num_minibatches must be a multiple of num_envs" in capsys.readouterr().err
    assert trainers.main("apg", ["--resume", "somewhere"]) == 2
    assert "--resume: " in capsys.readouterr().err
    assert trainers.main("ppo", ["--integrator", "leapfrog"]) == 2
    assert "integrator" in capsys.readouterr().err
    assert trainers.main("ppo", ["--learning-rate-schedule", "COSINE"]) == 2
    assert "learning_rate_schedule must be one of" in capsys.readouterr().err
    assert trainers.main("ppo", ["--num-timesteps", "abc"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--num-timesteps" in err


def test_resume_from_a_missing_folder_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert trainers.main("ppo", ["--resume", str(tmp_path / "missing"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err
    assert not out.exists()


@pytest.mark.slow
def test_two_forced_host_devices(tmp_path):
    """`python -m train ppo` trains on two host CPU devices by default (the flag must reach XLA before jax
    starts: a subprocess, with no device count of its own in XLA_FLAGS)."""
    out = tmp_path / "pmap"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_PLATFORMS"] = "cpu"
    cache = tmp_path / "compilation-cache"
    args = TINY + ["--num-timesteps", "20000", "--batch-size", "32", "--num-minibatches", "4", "--out", str(out)]
    args += ["--compilation-cache", str(cache)]
    result = subprocess.run(
        [sys.executable, "-m", "train", "ppo", *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=900
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "2 device(s)" in result.stdout
    assert "Failed to import warp" not in result.stdout + result.stderr
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["devices"] == 2 and manifest["compilation_cache"] == str(cache)
    assert list(cache.glob("*-cache")), "the compiled training programs should be in the cache"
    again = subprocess.run(
        [sys.executable, "-m", "train", "ppo", *args[:-4], "--out", str(tmp_path / "again"), *args[-2:]],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr[-3000:]
    assert "cpu_aot_loader" not in again.stderr, again.stderr[-3000:]  # a clean console on a warm cache
    _check_run_folder(out, "ppo", BUDGETS["ppo"])


def test_the_compilation_cache_flag_wins_over_the_environment_and_an_empty_one_turns_it_off(tmp_path):
    """JAX opens the cache `$JAX_COMPILATION_CACHE_DIR` names at its first compilation; the folder the flag names
    (or none, for '') takes over from then on. Cache files are named after the jitted function."""
    named, given = tmp_path / "named", tmp_path / "given"
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(named), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    for folder in ("", str(given)):
        script = "import jax, jax.numpy as jnp\nfrom train import flags\nx = jnp.ones((64, 64))\n"
        script += "def before(x):\n    return jnp.sin(x) @ x.T\ndef after(x):\n    return jnp.cos(x) @ x\n"
        script += f"jax.jit(before)(x).block_until_ready()\nflags.use_compilation_cache({folder!r})\n"
        script += "jax.jit(after)(x).block_until_ready()\n"
        subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, check=True, timeout=300)
        assert {"jit_before", "jit_after"} & {p.name.split("-")[0] for p in named.iterdir()} == {"jit_before"}
    assert {"jit_before", "jit_after"} & {p.name.split("-")[0] for p in given.iterdir()} == {"jit_after"}


@pytest.mark.slow
def test_a_run_whose_params_turn_non_finite_stops_with_an_error_and_reports_no_results(tmp_path, capsys):
    out = tmp_path / "nan"
    flags_ = TINY + _flags({**BUDGETS["ppo"], "num_evals": 3, "learning_rate": 1e6, "max_grad_norm": 0})
    assert trainers.main("ppo", flags_ + ["--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "training diverged: the params of seed 0 turned non-finite" in err
    assert not (out / "metrics.json").exists()  # no figures of a non-finite policy; a study retrains it
    assert not (out / "checkpoint" / "seed0" / "final").exists()
    best = checkpoint.load(out / "checkpoint" / "seed0" / "best")  # the best finite one is kept
    assert all(
        np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(best.params) if np.issubdtype(leaf.dtype, np.floating)
    )


@pytest.mark.parametrize(
    "flag, value, says",
    [
        ("--discounting", "2", "discounting must be in (0, 1]"),
        ("--reward-scaling", "1e38", "reward_scaling must be at most"),
        ("--learning-rate", "inf", "learning_rate must be finite"),
        ("--gae-lambda", "0", "gae_lambda must be in (0, 1]"),
        ("--seed", str(2**32), "seed must be in [0, 2**32 - seeds]"),  # jax.random.PRNGKey(2**32) is seed 0's key
        ("--seed", "-1", "seed must be in [0, 2**32 - seeds]"),
        ("--num-timesteps", str(2**63), "num_timesteps must train at most 2,147,483,647 env steps"),
        ("--seeds", str(10**9), "training 1,000,000,000 seed(s) of 256 envs needs at least"),  # not the OOM killer
    ],
)
def test_hyperparameters_out_of_range_exit_2_naming_the_field(capsys, flag, value, says):
    assert trainers.main("ppo", [flag, value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err
