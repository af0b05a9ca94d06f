"""SB3 adapter: SB3's checker, agreement with DummyVecEnv, the VecEnv interface, a short PPO run, the CLI."""

import os
import re
import tempfile
import warnings

import jax
import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor  # noqa: E402

from quadsim_jax.adapters.gymnasium import QuadSimGymEnv  # noqa: E402
from quadsim_jax.adapters.sb3 import QuadSimVecEnv  # noqa: E402

SHORT = {"t_end": 0.2}  # 10 steps per episode


@pytest.fixture(autouse=True)
def _one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_sb3_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(QuadSimGymEnv(nonlinear=True, stochastic=True), warn=True)


def test_vec_env_matches_sb3_dummy_vec_env_same_step_reset_and_infos():
    settings = dict(nonlinear=True, stochastic=True, soft_rate_limit=6.0, **SHORT)
    ours = QuadSimVecEnv(3, **settings)
    reference = DummyVecEnv([lambda: QuadSimGymEnv(**settings)] * 3)
    ours.seed(21)
    reference.seed(21)
    np.testing.assert_allclose(ours.reset(), reference.reset(), rtol=1e-5, atol=1e-5)
    rng = np.random.default_rng(2)
    terminations = truncations = 0
    returns, lengths = np.zeros(3), np.zeros(3, int)
    for _ in range(25):
        actions = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        actions[0] = 1.0  # env 0 terminates early on the low rate limit
        obs_a, rew_a, done_a, info_a = ours.step(actions)
        obs_b, rew_b, done_b, info_b = reference.step(actions)
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(done_a, done_b)
        returns += rew_a
        lengths += 1
        for i in np.flatnonzero(done_a):
            np.testing.assert_allclose(
                info_a[i]["terminal_observation"], info_b[i]["terminal_observation"], rtol=1e-4, atol=1e-4
            )
            episode = info_a[i]["episode"]
            assert episode["l"] == lengths[i] and episode["r"] == pytest.approx(returns[i], rel=1e-5)
            assert episode["t"] >= 0.0
            returns[i], lengths[i] = 0.0, 0
            assert info_a[i]["TimeLimit.truncated"] == info_b[i]["TimeLimit.truncated"]
            terminations += not info_a[i]["TimeLimit.truncated"]
            truncations += info_a[i]["TimeLimit.truncated"]
        for i in np.flatnonzero(~done_a):
            assert info_a[i] == {}
    assert terminations > 0 and truncations > 0
    assert obs_a.dtype == np.float32 and rew_a.dtype == np.float32 and done_a.dtype == np.bool_


def test_vec_env_interface():
    env = QuadSimVecEnv(4, nonlinear=False)
    assert env.render_mode is None and env.observation_space.shape == (6,) and env.action_space.shape == (3,)
    assert env.seed(3) == [3, 4, 5, 6]
    env.reset()
    env.step(np.full((4, 3), 0.5, np.float32))
    x = env.get_attr("x", [1, 2])
    assert len(x) == 2 and x[0].shape == (6,) and x[0][1] > 0  # phidot grew under a positive torque
    assert env.get_attr("step") == [1, 1, 1, 1]
    assert env.get_attr("config", 0)[0] == env.env.config
    assert env.has_attr("reference") and not env.has_attr("no_such_thing")
    assert env.env_method("get_wrapper_attr", "render_mode", indices=[0, 3]) == [None, None]
    with pytest.raises(AttributeError, match="env_method supports"):
        env.env_method("no_such_method")
    assert env.env_is_wrapped(VecMonitor) == [False] * 4
    for name in ("render_mode", "action_space", "observation_space", "config"):
        with pytest.raises(AttributeError, match=f"{name} is read-only"):
            env.set_attr(name, None)
    with pytest.raises(AttributeError, match="moves by step and reset only"):
        env.set_attr("x", 0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.zeros((3, 3), np.float32))


def test_vec_env_clips_every_finite_action_to_the_bound_and_non_finite_ones_give_no_torque():
    env = QuadSimVecEnv(3, nonlinear=False)
    env.reset()
    env.step(np.array([[1e300, -1e300, 0.0], [2.0, -7.0, 0.5], [np.nan, np.inf, -np.inf]], np.float64))
    x = np.stack(env.get_attr("x"))
    torque = np.stack(env.get_attr("torque"))
    u_limit = np.asarray(env.env.params.u_limit, np.float64)
    np.testing.assert_allclose(torque[0], [1.0, -1.0, 0.0] * u_limit, rtol=1e-6)  # 1e300 no longer overflows
    np.testing.assert_allclose(torque[1], [1.0, -1.0, 0.5] * u_limit, rtol=1e-6)
    np.testing.assert_allclose(torque[2], 0.0, atol=0.0)
    assert np.all(np.isfinite(x))


def test_short_ppo_run_through_the_vec_env(monkeypatch, tmp_path):
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's default logger makes a folder even when silent
    env = VecMonitor(QuadSimVecEnv(8, nonlinear=True, stochastic=True, t_end=1.0))
    model = sb3.PPO("MlpPolicy", env, n_steps=128, batch_size=256, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    episodes = list(model.ep_info_buffer)
    assert episodes and all(e["l"] <= 50 for e in episodes)
    assert all(-50.0 <= e["r"] <= 0.0 for e in episodes)  # per-step reward is in [-1, 0]


def test_sb3_policy_runs_predict_under_jit_and_vmap():
    from train.sb3_agents import sb3_policy

    env = QuadSimVecEnv(2, nonlinear=False)
    model = sb3.A2C("MlpPolicy", env, seed=0, device="cpu")
    policy = sb3_policy(model)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 6)).astype(np.float32)
    expected = model.predict(obs, deterministic=True)[0]
    batched = jax.jit(jax.vmap(lambda o: policy.apply((), o)[0]))(obs)
    single = jax.jit(lambda o: policy.apply((), o)[0])(obs[0])
    np.testing.assert_allclose(np.asarray(batched), expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(single), expected[0], rtol=1e-6)


@pytest.mark.slow
def test_cli_trains_evaluates_and_writes_the_comparison(tmp_path, monkeypatch):
    from train import cli
    from train.sb3_agents import main

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where SB3's default logger would make its folder
    out = tmp_path / "sb3"
    argv = ["--algos", "a2c", "--timesteps", "64", "--variants", "linear-deterministic", "--out", str(out)]
    argv += ["--no-progress-bar"]
    assert main("sb3", argv + ["--timing-repeats", "1"]) == 0
    # a run leaves nothing outside its folder (but torch's own compile cache, made by the first torch in a process)
    assert not [p for p in temp.iterdir() if not p.name.startswith("torchinductor_")]
    for name in (
        "a2c.zip",
        "comparison.md",
        "comparison.csv",
        "figure2.png",
        "training.json",
        "training_log.csv",
        "attitude_a2c.gif",
    ):
        assert os.path.exists(out / name)
    import csv

    with open(out / "training_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["agent"] for r in rows] == ["a2c"] * len(rows) and len(rows) >= 2
    assert all(int(r["eval_episodes"]) == 32 for r in rows) and int(rows[-1]["env_steps"]) >= 64
    assert list((out / "tensorboard" / "a2c").rglob("events.out.tfevents.*"))
    assert "A2C" in (out / "comparison.md").read_text()
    unlisted = {p.name for p in out.iterdir()} - {p.name for p in cli.run_outputs(out, "sb3")} - {cli.LOCK_FILE}
    assert not unlisted, f"--overwrite would leave {unlisted} behind: add them to train.cli.RUN_OUTPUTS"
    assert main("sb3", argv + ["--eval-only", "--timing-repeats", "1"]) == 0
    assert main("sb3", ["--algos", "dqn"]) == 2


ENV_ID = "quadsim_jax/NonlinearDeterministic-v0"


def test_make_vec_env_with_dummy_vec_env_renders_and_logs_episodes():
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(ENV_ID, n_envs=2, env_kwargs=SHORT)
    assert venv.render_mode == "rgb_array"
    venv.reset()
    frame = venv.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    infos = []
    for _ in range(10):
        infos += venv.step(np.ones((2, 3), np.float32))[3]
    assert [info["episode"]["l"] for info in infos if "episode" in info] == [10, 10]


def test_subproc_vec_env_with_the_default_start_method():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(f"quadsim_jax:{ENV_ID}", n_envs=2, env_kwargs=SHORT, vec_env_cls=SubprocVecEnv, seed=3)
    try:
        obs = venv.reset()
        assert obs.shape == (2, 6)
        obs, rewards, dones, infos = venv.step(np.zeros((2, 3), np.float32))
        assert obs.shape == (2, 6) and np.all(rewards <= 0) and not dones.any()
    finally:
        venv.close()


def test_vec_env_rgb_array_frames_follow_the_attitude_and_human_needs_a_display(monkeypatch):
    env = QuadSimVecEnv(2, render_mode="rgb_array", nonlinear=False)
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    env.reset()
    before = env.get_images()
    for _ in range(10):
        env.step(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32))
    after = env.get_images()
    assert len(after) == 2 and after[0].shape == before[0].shape and after[0].dtype == np.uint8
    assert np.any(after[0] != before[0])
    assert env.env_method("render", indices=[1])[0].shape == after[1].shape
    assert "linear-deterministic" in repr(env) and "num_envs=2" in repr(env)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="rgb_array"):
        QuadSimVecEnv(2, render_mode="human")


def test_vec_env_set_options_sets_the_next_episode():
    env = QuadSimVecEnv(2, nonlinear=False)
    env.set_options({"reference": [0.3, 0, 0.2, 0, 0.1, 0]})
    env.reset()
    np.testing.assert_allclose(env.get_attr("reference")[1], [0.3, 0, 0.2, 0, 0.1, 0], rtol=1e-6)
    env.reset()
    assert not np.allclose(env.get_attr("reference")[1], [0.3, 0, 0.2, 0, 0.1, 0])
    env.set_options([{"reference": np.zeros(6)}, {}])
    with pytest.raises(ValueError, match="same keys"):
        env.reset()
    env.reset()  # a refused set_options does not poison the resets after it
    env.set_options({"no_such_option": 1})
    with pytest.raises(ValueError):
        env.reset()
    assert env.reset().shape == (2, 6)


def test_a_negative_seed_is_refused_at_reset_as_gymnasium_refuses_it():
    env = QuadSimVecEnv(2)
    env.seed(-1)  # SB3 gives env i the seed -1 + i
    with pytest.raises(ValueError, match=re.escape("seed must be an int in [0, 2**32); got -1 (entry 0)")):
        env.reset()
    assert env.reset().shape == (2, 6)  # the refused seeds are forgotten, as refused options are


def test_the_step_budget_is_rounded_up_to_what_sb3_collects_at_once():
    from train.sb3_agents import whole_collections

    env = QuadSimVecEnv(3)
    ppo = sb3.PPO("MlpPolicy", env, device="cpu")  # n_steps 2048 per env: 6,144 a rollout
    assert whole_collections(ppo, 5000) == (6144, "rollouts of 2,048 steps x 3 envs")
    assert whole_collections(ppo, 6144)[0] == 6144
    sac = sb3.SAC("MlpPolicy", env, device="cpu")
    assert whole_collections(sac, 5000) == (5001, "steps of all 3 envs")
