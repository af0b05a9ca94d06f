"""SB3 adapter: SB3's checker, agreement with DummyVecEnv, the VecEnv interface, a short PPO run, the CLI."""

import os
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
    for _ in range(25):
        actions = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        actions[0] = 1.0  # env 0 terminates early on the low rate limit
        obs_a, rew_a, done_a, info_a = ours.step(actions)
        obs_b, rew_b, done_b, info_b = reference.step(actions)
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(done_a, done_b)
        for i in np.flatnonzero(done_a):
            np.testing.assert_allclose(
                info_a[i]["terminal_observation"], info_b[i]["terminal_observation"], rtol=1e-4, atol=1e-4
            )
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
    assert env.env_is_wrapped(VecMonitor) == [False] * 4
    with pytest.raises(ValueError, match="indices"):
        env.set_attr("render_mode", None, indices=[0])
    with pytest.raises(AttributeError):
        env.set_attr("x", 0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.zeros((3, 3), np.float32))


def test_short_ppo_run_through_the_vec_env():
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
def test_cli_trains_evaluates_and_writes_the_comparison(tmp_path):
    from train.sb3_agents import main

    out = tmp_path / "sb3"
    argv = ["--algos", "a2c", "--timesteps", "64", "--variants", "linear-deterministic", "--out", str(out)]
    assert main("sb3", argv + ["--timing-repeats", "1"]) == 0
    for name in ("a2c.zip", "comparison.md", "comparison.csv", "figure2.png", "training.json"):
        assert os.path.exists(out / name)
    assert "A2C" in (out / "comparison.md").read_text()
    assert main("sb3", argv + ["--eval-only", "--timing-repeats", "1"]) == 0
    with pytest.raises(ValueError, match="--algos"):
        main("sb3", ["--algos", "dqn"])
