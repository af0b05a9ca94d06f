"""Gymnasium adapters: checker, agreement with the core, gymnasium's own vector autoreset, spaces, errors."""

import math
import re
import warnings

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from quadsim_jax import make
from quadsim_jax.adapters._batched import observation_bound
from quadsim_jax.adapters.gymnasium import QuadSimGymEnv, QuadSimVectorEnv
from quadsim_jax.variants import VARIANTS, register_gymnasium
from tests.paper_reference import SOFT, wrap

register_gymnasium()
SHORT = {"t_end": 0.2}  # 10 steps per episode


@pytest.mark.parametrize("env_id", ["quadsim_jax/LinearDeterministic-v0", "quadsim_jax/NonlinearStochastic-v0"])
def test_gymnasium_check_env_passes_without_warnings(env_id):
    """The checker's own render loop builds every declared mode, "human" included, which needs a display:
    the rgb_array mode is checked with the checker's render check directly instead."""
    env = gymnasium.make(env_id, disable_env_checker=True, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
        env.reset(seed=0)
        env_render_passive_checker(env)


def test_registered_ids_build_their_variant_and_pass_keywords_through():
    assert len(VARIANTS) == 4
    for variant in VARIANTS:
        env = gymnasium.make(variant.gym_id, t_end=1.0, inertia=(0.01, 0.02, 0.03)).unwrapped
        assert isinstance(env, QuadSimGymEnv)
        config = env.env.config
        assert (config.nonlinear, config.stochastic) == (variant.nonlinear, variant.stochastic)
        assert env.env.config.episode_steps == 50
        np.testing.assert_allclose(np.asarray(env.env.params.inertia), [0.01, 0.02, 0.03], rtol=1e-6)
    vec = gymnasium.make_vec("quadsim_jax/LinearStochastic-v0", num_envs=3, t_end=1.0)
    assert isinstance(vec, QuadSimVectorEnv) and vec.num_envs == 3
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


def test_training_ready_ids_scale_observations_by_their_limits_and_never_terminate_on_the_soft_limit():
    for variant in VARIANTS:
        env = gymnasium.make(variant.training_id, t_end=1.0).unwrapped
        config = env.env.config
        assert (config.nonlinear, config.stochastic) == (variant.nonlinear, variant.stochastic)
        assert config.observation_scale == "limits" and config.random_initial_attitude
        assert not config.terminate_on_soft_limit
        np.testing.assert_array_equal(env.observation_space.high[::2], 1.0)  # angle errors over pi
        assert np.all(np.isinf(env.observation_space.high[1::2]))  # no soft-limit termination: rates unbounded
    paper = gymnasium.make("quadsim_jax/NonlinearStochastic-v0").unwrapped.env
    bounded = make(stochastic=True, observation_scale="limits")  # the paper's termination: bounded rates
    np.testing.assert_allclose(observation_bound(bounded)[1::2] * 35.0, observation_bound(paper)[1::2], rtol=1e-6)
    ready = gymnasium.make("quadsim_jax/NonlinearDeterministicTraining-v0")
    obs, _ = ready.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(250):  # spin up: rates far past 35 rad/s, no termination
        obs, reward, terminated, truncated, info = ready.step(np.sign(rng.standard_normal(3)).astype(np.float32))
        assert not terminated and reward < 0
        error = info["reference"] - info["x"]
        np.testing.assert_allclose(wrap(obs * SOFT - error)[::2], 0.0, atol=1e-5)  # angles over pi, wrapped
        np.testing.assert_allclose(obs[1::2] * 35.0, error[1::2], rtol=1e-5, atol=1e-4)  # rates over 35 rad/s
    assert truncated and np.abs(obs[::2]).max() <= 1.0


def test_trajectory_equals_the_core_for_the_same_seed_and_actions_across_episodes():
    settings = dict(nonlinear=True, stochastic=True, reset_mode="persistent", **SHORT)
    env, core = QuadSimGymEnv(**settings), make(**settings)
    step, next_episode = jax.jit(core.step), jax.jit(core.next_episode)
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=11)
    state = core.reset(jax.random.PRNGKey(11))
    episodes = 0
    for _ in range(25):
        np.testing.assert_allclose(obs, np.asarray(state.obs), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(info["x"], np.asarray(state.x), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(info["reference"], np.asarray(state.reference), rtol=1e-6)
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        state = step(state, action)
        assert obs.dtype == np.float32 and isinstance(reward, float)
        assert math.isclose(reward, float(state.reward), rel_tol=1e-5)
        assert (terminated, truncated) == (bool(state.terminated), bool(state.truncated))
        np.testing.assert_allclose(info["torque"], np.asarray(state.torque), rtol=1e-6)
        assert math.isclose(info["time"], float(state.time), rel_tol=1e-6)
        if terminated or truncated:
            episodes += 1
            obs, info = env.reset()
            state = next_episode(state)
    assert episodes == 2


def test_info_rotor_speeds_realise_the_torque_with_the_paper_mixing():
    env = QuadSimGymEnv(nonlinear=False)
    _, info = env.reset(seed=0)
    p = env.env.params
    m, g, b, k, d = (float(v) for v in (p.mass, p.gravity, p.thrust_coeff, p.drag_coeff, p.arm))
    np.testing.assert_allclose(info["rotor_speeds"], np.full(4, math.sqrt(m * g / (4 * b))), rtol=1e-6)
    _, _, _, _, info = env.step(np.array([0.2, -0.3, 0.5], np.float32))
    w2 = info["rotor_speeds"].astype(np.float64) ** 2
    u = [d * b * (w2[3] - w2[1]), d * b * (w2[0] - w2[2]), k * (w2[0] + w2[2] - w2[1] - w2[3])]
    np.testing.assert_allclose(u, info["torque"], rtol=1e-3)
    np.testing.assert_allclose(b * w2.sum(), m * g, rtol=1e-5)


def test_observation_bounds_are_finite_float32_and_hold_under_full_torque():
    env = QuadSimGymEnv(nonlinear=True, soft_rate_limit=30.0)
    space = env.observation_space
    assert space.dtype == np.float32 and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    np.testing.assert_allclose(space.high[[0, 2, 4]], np.pi, rtol=1e-7)
    obs, _ = env.reset(seed=0)
    peak = np.abs(obs)
    terminated = False
    while not terminated:
        obs, _, terminated, truncated, _ = env.step(np.ones(3, np.float32))
        peak = np.maximum(peak, np.abs(obs))
        assert space.contains(obs) and not truncated
    assert peak[1] > 25.0  # the test really drives the rates up to the soft limit
    unbounded = QuadSimGymEnv(terminate_on_soft_limit=False).observation_space
    assert np.all(np.isinf(unbounded.high[[1, 3, 5]])) and np.all(np.isfinite(unbounded.high[[0, 2, 4]]))


def test_vector_env_matches_gymnasium_sync_vector_env_next_step_autoreset():
    settings = dict(nonlinear=True, stochastic=True, soft_rate_limit=6.0, **SHORT)
    ours = QuadSimVectorEnv(3, **settings)
    reference = SyncVectorEnv([lambda: QuadSimGymEnv(**settings)] * 3, autoreset_mode=AutoresetMode.NEXT_STEP)
    obs_a, _ = ours.reset(seed=5)
    obs_b, _ = reference.reset(seed=5)
    np.testing.assert_allclose(obs_a, obs_b, rtol=1e-5, atol=1e-5)
    rng = np.random.default_rng(1)
    ended = autoresets = 0
    ended_now = np.zeros(3, bool)
    for _ in range(30):
        actions = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        actions[0] = 1.0  # env 0 terminates early on the low rate limit
        was_done = ended_now
        obs_a, rew_a, term_a, trunc_a, info_a = ours.step(actions)
        obs_b, rew_b, term_b, trunc_b, _ = reference.step(actions)
        np.testing.assert_allclose(obs_a, obs_b, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(rew_a, rew_b, rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(term_a, term_b)
        np.testing.assert_array_equal(trunc_a, trunc_b)
        assert np.all(rew_a[was_done] == 0) and not np.any((term_a | trunc_a)[was_done])
        ended_now = term_a | trunc_a
        ended += int(term_a.sum())
        autoresets += int(was_done.sum())
        assert info_a["x"].shape == (3, 6) and info_a["_x"].all()
    assert ended > 0 and autoresets > 3
    assert obs_a.dtype == np.float32 and rew_a.dtype == np.float64 and term_a.dtype == np.bool_


def test_vector_env_per_env_seeds_and_reset_mask():
    vec = QuadSimVectorEnv(3, nonlinear=False)
    obs, _ = vec.reset(seed=[4, None, 9])
    single = QuadSimGymEnv(nonlinear=False)
    np.testing.assert_allclose(obs[0], single.reset(seed=4)[0], rtol=1e-6)
    np.testing.assert_allclose(obs[2], single.reset(seed=9)[0], rtol=1e-6)
    vec.step(np.zeros((3, 3), np.float32))
    before = vec.state.step
    obs2, _ = vec.reset(seed=[0, 1, 4], options={"reset_mask": np.array([False, False, True])})
    np.testing.assert_array_equal(np.asarray(vec.state.step), [int(before[0]), int(before[1]), 0])
    np.testing.assert_allclose(obs2[2], obs[0], rtol=1e-6)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="integrator"):
        QuadSimGymEnv(integrator="bogus")
    with pytest.raises(ValueError, match="render_mode"):
        QuadSimGymEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="num_envs"):
        QuadSimVectorEnv(0)
    with pytest.raises(ValueError, match="env or settings"):
        QuadSimGymEnv(env=make(), t_end=1.0)
    env = QuadSimGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"state": 1})
    vec = QuadSimVectorEnv(2)
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0])})


def test_every_finite_action_clips_to_the_bound_and_non_finite_ones_give_no_torque():
    # 1e300 overflows float32: it must clip to +1 like any large finite action, not turn inf (0 torque).
    env, vec = QuadSimGymEnv(), QuadSimVectorEnv(2)
    u_limit = np.asarray(env.env.params.u_limit, np.float64)
    for action, torque in (
        ([1e300, -1e300, 0.0], [1.0, -1.0, 0.0]),
        ([2.0, -7.0, 0.5], [1.0, -1.0, 0.5]),
        ([np.nan, np.inf, -np.inf], [0.0, 0.0, 0.0]),
    ):
        env.reset(seed=0)
        info = env.step(np.array(action, np.float64))[4]
        np.testing.assert_allclose(info["torque"], torque * u_limit, rtol=1e-6)
        vec.reset(seed=0)
        infos = vec.step(np.array([action, action], np.float64))[4]
        np.testing.assert_allclose(infos["torque"], np.stack([torque * u_limit] * 2), rtol=1e-6)


def test_rgb_array_frames_change_with_the_attitude_and_render_fps_is_the_control_rate():
    env = QuadSimGymEnv(render_mode="rgb_array", nonlinear=False, control_freq=25.0, sim_freq=250.0)
    assert env.metadata["render_fps"] == 25.0 and "rgb_array" in env.metadata["render_modes"]
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(5):
        env.step(np.array([1.0, 0.0, 0.0], np.float32))
    assert np.any(env.render() != first)
    assert "linear-deterministic" in repr(env)


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="no display.*rgb_array"):
        QuadSimGymEnv(render_mode="human")


def test_vector_env_renders_one_frame_per_env():
    vec = QuadSimVectorEnv(3, render_mode="rgb_array", **SHORT)
    vec.reset(seed=0)
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 3 and frames[0].dtype == np.uint8


def test_frame_collection_of_a_whole_episode():
    from gymnasium.wrappers import RenderCollection

    env = RenderCollection(gymnasium.make("quadsim_jax/NonlinearDeterministic-v0", render_mode="rgb_array", t_end=1.0))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        done = terminated or truncated
    frames = env.render()
    assert len(frames) == 51 and frames[0].shape == frames[-1].shape


def test_spec_max_episode_steps_is_the_episode_length_and_the_env_truncates_there():
    assert gymnasium.make("quadsim_jax/LinearDeterministic-v0").spec.max_episode_steps == 250
    env = gymnasium.make("quadsim_jax/LinearDeterministic-v0", t_end=0.48, control_freq=25.0, sim_freq=250.0)
    assert env.spec.max_episode_steps == 12 and env.unwrapped.env.config.episode_steps == 12
    env.reset(seed=0)
    flags = [env.step(np.zeros(3, np.float32))[3] for _ in range(12)]
    assert flags == [False] * 11 + [True]
    assert env.unwrapped.state.truncated  # the core's own flag, not only the TimeLimit's


def test_reset_options_set_the_episode_only_and_are_validated():
    env = QuadSimGymEnv(nonlinear=False)
    reference = np.array([0.5, 0.0, 0.0, 0.0, -0.5, 0.0])
    _, info = env.reset(seed=1, options={"reference": reference, "initial_state": [0.1, 0, 0, 0, 0, 0]})
    np.testing.assert_allclose(info["reference"], reference, rtol=1e-6)
    np.testing.assert_allclose(info["x"], [0.1, 0, 0, 0, 0, 0], rtol=1e-6)
    _, info = env.reset()
    assert not np.allclose(info["reference"], reference)  # the next episode draws its own reference again
    with pytest.raises(ValueError, match="reference"):
        env.reset(options={"reference": [np.nan] * 6})
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(options={"initial_state": [0.0, 1e9, 0, 0, 0, 0]})
    with pytest.raises(ValueError, match="reference.*initial_state"):
        env.reset(options={"state": 1})
    vec = QuadSimVectorEnv(2, nonlinear=False)
    rows = np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 1.0, 0, 0, 0]])
    _, infos = vec.reset(seed=0, options={"reference": rows})
    np.testing.assert_allclose(infos["reference"], rows, rtol=1e-6)
    _, infos = vec.reset(seed=0, options={"initial_state": np.zeros(6)})
    np.testing.assert_allclose(infos["x"], np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"\(2, 6\)"):
        vec.reset(options={"reference": np.zeros((3, 6))})


@pytest.mark.parametrize("seed, says", [([1, -1], "got -1 (entry 1)"), ([0, 2**32], "got 4294967296 (entry 1)")])
def test_seeds_outside_uint32_are_refused_in_a_list_as_alone(seed, says):
    from quadsim_jax.adapters.gymnasium import QuadSimVectorEnv

    env = QuadSimVectorEnv(2)
    with pytest.raises(ValueError, match=re.escape(f"seed must be an int in [0, 2**32); {says}")):
        env.reset(seed=seed)
    assert env.reset(seed=[1, 2**32 - 1])[0].shape == (2, 6)


def test_record_video_writes_every_frame_of_an_episode(tmp_path):
    moviepy = pytest.importorskip("moviepy")  # the `video` extra
    import gymnasium as gym
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("quadsim_jax/NonlinearDeterministic-v0", render_mode="rgb_array", t_end=1.0),
        str(tmp_path),
        episode_trigger=lambda episode: True,
    )
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        steps, done = steps + 1, terminated or truncated
    env.close()
    (video,) = tmp_path.glob("*.mp4")
    with moviepy.VideoFileClip(str(video)) as clip:
        assert clip.fps == 50 and clip.size == [480, 360]
        assert abs(clip.duration - (steps + 1) / 50) <= 1 / 50  # the reset's frame and one per step
