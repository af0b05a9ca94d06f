"""The benchmarks run end to end (`--quick`), and their hand counts and peer env agree with independent sums."""

import json
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

import quadsim_jax
from benchmarks import brax_trainers, gpu_sweep, paper_baseline, roofline
from quadsim_jax.config import EnvConfig


@pytest.mark.slow
def test_quick_run_writes_results_and_plot(tmp_path):
    # Training is left out: `training.measure` runs in the versions benchmark's test below.
    cmd = [sys.executable, "-m", "benchmarks", "--quick", "--out", str(tmp_path), "--skip", "training"]
    subprocess.run(cmd, check=True, timeout=900)
    results = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "throughput.png").stat().st_size > 0
    rows = results["throughput"]["rows"]
    assert {r["variant"] for r in rows} == {
        "nonlinear-deterministic",
        "nonlinear-stochastic",
        "linear-deterministic",
        "linear-stochastic",
    }
    assert all(r["steps_per_s"] > 0 and r["compile_s"] > 0 and r["finite_fraction"] == 1.0 for r in rows)
    assert results["paper_baseline"]["vectorized"] and not results["paper_baseline_lean"]["vectorized"]
    goals = results["goals"]["goals"]
    assert set(goals) == {
        "plain_vmap_131072",
        "batched_api_best",
        "stochastic_slowdown_16384",
        "speedup_vs_paper",
        "speedup_vs_paper_lean",
    }
    assert all(g["measured"] > 0 and g["met"] is None for g in goals.values())  # a quick run judges no goal
    assert [r["devices"] for r in results["goals"]["batched_api"]] == [results["machine"]["cpu_count"]] * 2
    one_core = results["goals"]["plain_vmap_one_core"]
    assert one_core is None or (one_core["steps_per_s"] > 0 and one_core["finite_fraction"] == 1.0)
    assert results["paper_baseline_lean"]["steps_per_s"] > 0 and results["roofline"]["matmul"]["gflops"] > 0
    assert results["speedup_vs_paper"]["best_sharded"] > 0 and results["speedup_vs_paper_lean"]["one_env"] > 0
    sharded = results["sharding"]["rows"]
    assert [(r["devices"], r["chunk_size"]) for r in sharded] == [(1, None), (2, None), (2, 16)]
    adapters = results["adapters"]
    assert adapters["vector_small"]["num_envs"] == 8 and adapters["vector_small"]["env_steps_per_s"] > 0
    assert adapters["render"]["frames"] == 251 and adapters["render"]["seconds"] > 0
    assert "training" not in results
    (export,) = results["export"]["rows"]  # a quick run: PPO's default policy
    assert export["algo"] == "ppo" and export["flash_bytes"] > 0 and export["jax_us_per_call"] > 0
    assert shutil.which("cc") is None or export["c_ns_per_call"] > 0
    assert "onnx_skipped" in export or export["onnx_us_per_call"] > 0


def test_state_bytes_per_env_match_the_fields():
    from benchmarks.throughput import state_bytes

    env = quadsim_jax.make()
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    # x, obs, reference (6 each), torque (3), time, reward as float32; step int32; two bools; a uint32 key
    # pair; no delayed actions, no measured state, no params: a plain vmap of reset holds nothing twice.
    slim = 4 * (3 * 6 + 3 + 2) + 4 + 2 + 8
    assert state_bytes(jax.vmap(env.reset)(keys), 4) == slim == 106
    stochastic = quadsim_jax.make(stochastic=True)
    assert state_bytes(jax.vmap(stochastic.reset)(keys), 4) == slim + 4 * 6
    # Parameters given to reset are carried per env: inertia 3, six scalars, soft limits 3, input cap 3, tau 1,
    # four noise moments 6 each, q 6, r 3, initial state 6 and reference 6 floats.
    carried = jax.vmap(env.reset, in_axes=(0, None))(keys, env.params)
    assert state_bytes(carried, 4) == slim + 4 * (3 + 6 + 3 + 3 + 1 + 6 * 4 + 6 + 3 + 6 + 6)


def test_dopri5_flop_count_by_hand():
    # Per substep: the stage rates need 0+1+2+3+4+5 = 15 multiply-adds each (3 rates, 2 flops) = 90; the new
    # rates 5 nonzero weights of b x 3 x 2 = 30; the new angles angles + h rates (3 x 2) plus the 4 nonzero
    # weights of b @ A = b (1 - c) (entry 2: b_2 = 0; the last: c = 1) x 3 x 2 = 30; the field
    # 6 stages x 3 rates x 4 = 72; the actuator update 9. Five substeps at 250 / 50 Hz.
    flops = roofline.flops_per_env_step(EnvConfig())
    assert flops["integrator_per_substep"] == 90 + 30 + 30 + 72 + 9
    assert flops["integrator"] == 5 * 231
    linear = roofline.flops_per_env_step(EnvConfig(nonlinear=False))
    assert linear["integrator_per_substep"] == 90 + 30 + 30 + 6 * 3 + 9


@pytest.mark.parametrize("vectorized", [True, False])
def test_paper_style_peer_tracks_the_jax_env_in_float64(vectorized):
    with jax.enable_x64(True):
        env = quadsim_jax.make(nonlinear=True, reference=(1.0, 0.0, -0.5, 0.0, 2.0, 0.0))
        state = env.reset(jax.random.PRNGKey(0))
        peer = paper_baseline.PaperStyleEnv(nonlinear=True, vectorized=vectorized)
        peer.reference = np.asarray(state.reference)
        obs = peer._wrap(peer.reference - peer.x)
        for _ in range(25):
            action = paper_baseline.pd_action(obs)
            obs, reward, _, _ = peer.step(action)
            state = env.step(state, action)
        # scipy's RK45 runs at its default rtol 1e-3 (as the paper did) inside max_step 1/250.
        np.testing.assert_allclose(np.asarray(state.x), peer.x, atol=2e-3)
        assert float(state.reward) == pytest.approx(reward, rel=1e-2)


@pytest.mark.parametrize("nonlinear", [True, False])
def test_peer_column_field_is_the_model_on_every_column(nonlinear):
    peer = paper_baseline.PaperStyleEnv(nonlinear=nonlinear)
    x = np.random.default_rng(0).normal(scale=3.0, size=(6, 4))
    u = (0.3, -0.2, 0.1) * peer.u_max
    ixx, iyy, izz = peer.inertia
    p, q, r = x[1], x[3], x[5]
    gyro = (iyy - izz) * q * r, (izz - ixx) * p * r, (ixx - iyy) * p * q
    gyro = gyro if nonlinear else np.zeros((3, 4))
    expected = np.array([p, (gyro[0] + u[0]) / ixx, q, (gyro[1] + u[1]) / iyy, r, (gyro[2] + u[2]) / izz])
    np.testing.assert_allclose(peer.xdot_columns(0.0, x, *u), expected, rtol=1e-12)
    for k in range(4):
        np.testing.assert_allclose(peer.xdot(0.0, x[:, k], u), expected[:, k], rtol=1e-12)


@pytest.mark.slow
def test_gpu_sweep_refuses_without_gpu_and_runs_when_allowed(tmp_path):
    if jax.default_backend() == "gpu":
        pytest.skip("a GPU is present")
    with pytest.raises(SystemExit, match="no GPU"):
        gpu_sweep.main(["--out", str(tmp_path)])
    gpu_sweep.main(["--quick", "--allow-cpu", "--out", str(tmp_path)])
    results = json.loads((tmp_path / "gpu_results.json").read_text())
    assert results["device_kind"] == jax.devices()[0].device_kind and results["rows"]
    assert {r["variant"] for r in results["rows"]} == {"nonlinear-deterministic", "nonlinear-stochastic"}
    assert results["batched_api"][0]["batch"] == 32 and results["best_steps_per_s"] > 0


@pytest.mark.slow
def test_versions_benchmark_runs_a_stack_and_writes_its_section(tmp_path):
    from benchmarks import versions

    results_md = tmp_path / "RESULTS.md"
    results_md.write_text(f"# Results\n\n{versions.MARKERS[0]}\nold table\n{versions.MARKERS[1]}\n\n## History\n")
    cmd = [sys.executable, "-m", "benchmarks.versions", "--quick", "--rounds", "1", "--rewards", "--algos", "apg"]
    cmd += ["--python", sys.executable, "--out", str(tmp_path), "--results", str(results_md)]
    subprocess.run(cmd, check=True, timeout=1500, capture_output=True)
    (stack,) = json.loads((tmp_path / "versions.json").read_text())["stacks"]
    assert stack["jax"] == jax.__version__ and set(stack["plain"]) == {"64", "256", "512"}
    assert min(stack["plain"].values()) > 0 and stack["batched_api"] > 0 and stack["train_ppo_s"] > 0
    assert {algo: len(r) for algo, r in stack["rewards"].items()} == {"apg": 2}
    assert all(np.isfinite(r) and r < 0 for rewards in stack["rewards"].values() for r in rewards)
    text = results_md.read_text()
    assert "old table" not in text and text.endswith("## History\n") and text.count(versions.MARKERS[0]) == 1
    assert f"| jax {jax.__version__} (Python" in text and "| APG paper test, seeds 0-1 |" in text


def test_versions_table_sets_stacks_side_by_side_with_ratios_against_the_first():
    from benchmarks import versions

    def stack(jax_version, scale):
        return {
            "jax": jax_version,
            "python": "3.12.1",
            "plain": {"1024": 4e6 * scale, "16384": 8e6 * scale},
            "compile_s": 2.0 / scale,
            "stochastic_slowdown": 2.0,
            "batched_api": 1e7 * scale,
            "train_ppo_s": 60.0 / scale,
            "rewards": {"ppo": [-0.95, -0.97, -0.96]},
        }

    results = {"date": "d", "cpu": "c", "cpu_count": 2, "rounds": 1, "stacks": [stack("0.9.2", 1), stack("0.12.1", 2)]}
    rows = {line.split(" | ")[0]: line for line in versions.markdown(results).splitlines() if line.startswith("| ")}
    assert rows["| plain scan, 16,384 envs (M env steps/s)"].endswith("| 8.00 | 16.00 (2.00x) |")
    assert rows["| compile of that scan (s)"].endswith("| 2.00 | 1.00 (2.00x) |")  # fewer seconds: faster
    assert rows["| stochastic slowdown (det / sto)"].endswith("| 2.00 | 2.00 (1.00x) |")
    assert rows["| `python -m train ppo`, whole command (s)"].endswith("| 60.0 | 30.0 (2.00x) |")
    # mean and Student-t interval of (-0.95, -0.97, -0.96): -0.96 +- 4.303 * 0.01 / sqrt(3)
    assert rows["| PPO paper test, seeds 0-2"].endswith("| -0.960 [-0.985, -0.935] (worst -0.970) |")


@pytest.mark.slow
def test_sb3_threads_benchmark_times_both_settings(tmp_path):
    pytest.importorskip("stable_baselines3")
    from benchmarks import sb3_threads

    assert (
        sb3_threads.main(
            ["--timesteps", "128", "--envs", "2", "--n-steps", "64", "--rounds", "1", "--out", str(tmp_path)]
        )
        == 0
    )
    result = json.loads((tmp_path / "sb3_threads.json").read_text())
    assert set(result["rates"]) == {str(result["default_threads"]), "1"}
    assert all(rate > 0 for rates in result["rates"].values() for rate in rates) and result["speedup_one_thread"] > 0


@pytest.mark.skipif(not brax_trainers.brax_own_trainers_run(), reason="brax's own trainers need jax < 0.10")
def test_brax_trainers_benchmark_scores_each_seed_of_brax_own_ppo(tmp_path):
    out = tmp_path / "brax.json"
    brax_trainers.main(["--algos", "ppo", "--seeds", "2", "--quick", "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["lqr"] == pytest.approx(-0.928, abs=5e-4)  # LQR on the paper's test, as the study scores it
    ppo = result["trainers"]["brax_ppo"]
    rewards = np.array(ppo["rewards"])
    assert rewards.shape == (2,) and np.isfinite(rewards).all() and (rewards < 0).all()
    assert ppo["mean"] == pytest.approx(rewards.mean()) and ppo["worst"] == rewards.min()
    assert ppo["ci95"][0] <= ppo["mean"] <= ppo["ci95"][1] and ppo["env_steps"] == 20_480


@pytest.mark.skipif(brax_trainers.brax_own_trainers_run(), reason="brax's own trainers run on this jax")
def test_brax_trainers_benchmark_refuses_in_one_line_where_brax_own_trainers_cannot_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        brax_trainers.main(["--algos", "ppo", "--seeds", "2", "--out", str(tmp_path / "brax.json")])
    assert exit_info.value.code == 1 and not (tmp_path / "brax.json").exists()
    assert "brax's own trainers need jax < 0.10" in capsys.readouterr().err
