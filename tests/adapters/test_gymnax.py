"""The gymnax adapter: the protocol's auto-reset, truncation vs termination, keys, params, and gymnax's wrappers."""

from importlib import metadata

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")

from gymnax.environments import spaces  # noqa: E402
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper  # noqa: E402

from quadsim_jax.adapters import gymnax as adapter  # noqa: E402
from quadsim_jax.config import make_params  # noqa: E402

EPISODE_STEPS = 5  # t_end = 0.1 s at 50 Hz
SHORT = {"t_end": EPISODE_STEPS / 50.0}
GYMNAX_1 = int(metadata.version("gymnax").split(".")[0]) >= 1  # six-value step in its wrappers, five before


def _wrapped_angles(error):
    error = np.array(error, np.float64)
    error[..., ::2] = (error[..., ::2] + np.pi) % (2 * np.pi) - np.pi
    return error


def _paper_reward(error, torque):
    params = make_params()
    cost = np.sum(np.asarray(params.q_matrix_diag) * error**2, -1) + np.sum(
        np.asarray(params.r_matrix_diag) * torque**2, -1
    )
    return -cost / float(params.cost_normaliser)


def _keys(seed, n):
    return jax.random.split(jax.random.PRNGKey(seed), n)


def test_reset_obs_reward_and_spaces_follow_the_paper():
    env, params = adapter.make(random_initial_attitude=True)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    core = state.core
    np.testing.assert_allclose(obs, _wrapped_angles(np.asarray(core.reference) - np.asarray(core.x)), atol=1e-5)
    obs, state, reward, terminated, truncated, info = env.step(
        jax.random.PRNGKey(1), state, jnp.array([0.5, -0.2, 0.1])
    )
    error = _wrapped_angles(np.asarray(state.core.reference) - np.asarray(state.core.x))
    np.testing.assert_allclose(reward, _paper_reward(error, np.asarray(state.core.torque)), rtol=1e-5)
    np.testing.assert_allclose(obs, error, atol=1e-5)
    assert obs.dtype == jnp.float32 and reward.shape == () and not terminated and not truncated
    assert int(state.time) == 1 and float(info["discount"]) == 1.0

    action_space, observation_space = env.action_space(params), env.observation_space(params)
    assert isinstance(action_space, spaces.Box) and isinstance(observation_space, spaces.Box)
    assert action_space.shape == (env.num_actions,) == (3,) and observation_space.shape == (6,)
    np.testing.assert_array_equal(np.asarray(observation_space.high)[::2], np.float32(np.pi))
    assert bool(observation_space.contains(obs)) and bool(
        action_space.contains(action_space.sample(jax.random.PRNGKey(2)))
    )
    assert env.name == "QuadSim-v0" and params.max_steps_in_episode == 250


def test_time_limit_is_truncation_and_the_auto_reset_starts_a_new_episode():
    env, params = adapter.make(**SHORT)
    step = jax.jit(env.step)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    first_reference = np.asarray(state.core.reference)
    for k, key in enumerate(_keys(1, EPISODE_STEPS), start=1):
        last_state = state
        obs, state, reward, terminated, truncated, info = step(key, state, jnp.zeros(3))
        assert not terminated and bool(truncated) == (k == EPISODE_STEPS), k
    # zero torque from rest: the last observation is the first episode's constant error, the new one's differs
    held = _wrapped_angles(first_reference - np.asarray(last_state.core.x))
    np.testing.assert_allclose(info["final_observation"], held, atol=1e-6)
    np.testing.assert_allclose(reward, _paper_reward(held, np.zeros(3)), rtol=1e-5)
    assert float(info["discount"]) == 1.0 and bool(info["truncated"]) and not bool(info["terminated"])
    assert int(state.time) == 0
    assert np.all(np.abs(np.asarray(state.core.reference)[::2] - first_reference[::2]) > 1e-6)
    np.testing.assert_allclose(
        obs, _wrapped_angles(np.asarray(state.core.reference) - np.asarray(state.core.x)), atol=1e-6
    )


def test_soft_limit_is_termination_with_zero_discount_and_done_in_the_legacy_step():
    """Full roll torque from rest on the linear model: phidot = U1_max / Ixx * t passes 35 rad/s at step 30."""
    params = make_params()
    expected = int(np.ceil(35.0 / (float(params.u_max[0] / params.inertia[0]) * 0.02)))
    for make in (adapter.make, adapter.make_legacy):
        env, env_params = make(nonlinear=False, t_end=1.0)
        step = jax.jit(env.step)
        _, state = env.reset(jax.random.PRNGKey(0), env_params)
        for k, key in enumerate(_keys(1, expected), start=1):
            out = step(key, state, jnp.array([1.0, 0.0, 0.0]))
            state, info = out[1], out[-1]
            assert bool(info["terminated"]) == (k == expected), k
        assert float(info["discount"]) == 0.0 and not bool(info["truncated"])
        assert abs(float(info["final_observation"][1])) > 35.0 and int(state.time) == 0
        assert bool(out[3]), "terminated (six values) or done (five values)"


def test_legacy_step_env_folds_the_time_limit_into_done_and_the_new_step_env_does_not():
    for make, done_at_limit in ((adapter.make, False), (adapter.make_legacy, True)):
        env, params = make(**SHORT)
        _, state = env.reset(jax.random.PRNGKey(0), params)
        for key in _keys(1, EPISODE_STEPS):
            obs, state, reward, done, info = env.step_env(key, state, jnp.zeros(3), params)
        assert bool(done) == done_at_limit and bool(env.is_truncated(state, params))
        assert int(state.time) == EPISODE_STEPS, "step_env never resets"


def test_every_random_draw_comes_from_the_keys_passed_in():
    env, params = adapter.make(stochastic=True)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    a = env.step(jax.random.PRNGKey(1), state, jnp.zeros(3), params)
    b = env.step(jax.random.PRNGKey(1), state, jnp.zeros(3), params)
    c = env.step(jax.random.PRNGKey(2), state, jnp.zeros(3), params)
    chex.assert_trees_all_equal(a, b)
    assert not np.allclose(a[0], c[0]), "another key must draw other measurement noise"
    # deterministic dynamics: the key only reaches the auto-reset
    env, params = adapter.make()
    _, state = env.reset(jax.random.PRNGKey(0), params)
    np.testing.assert_array_equal(
        env.step(jax.random.PRNGKey(1), state, jnp.ones(3))[0], env.step(jax.random.PRNGKey(2), state, jnp.ones(3))[0]
    )


def test_params_are_randomised_per_episode_within_the_settings_ranges():
    env, params = adapter.make(inertia_randomization=0.3, motor_randomization=0.2, **SHORT)
    nominal = np.asarray(params.env.inertia)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(_keys(0, 64), params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None, None)))
    drawn = [np.asarray(states.core.params.inertia)]
    for key in jax.random.split(jax.random.PRNGKey(1), EPISODE_STEPS):
        _, states, *_ = step(jax.random.split(key, 64), states, jnp.zeros(3), params)
    drawn.append(np.asarray(states.core.params.inertia))
    for inertia in drawn:
        assert np.all(inertia >= 0.7 * nominal - 1e-9) and np.all(inertia <= 1.3 * nominal + 1e-9)
        assert np.all(inertia.std(0) > 0.1 * nominal)
    assert np.all(np.abs(drawn[1] - drawn[0]) > 0), "each episode draws its own parameters"
    # given parameters are where an episode starts from
    heavy = params.replace(env=params.env.replace(inertia=params.env.inertia * 2))
    _, state = env.reset(jax.random.PRNGKey(3), heavy)
    assert np.all(np.asarray(state.core.params.inertia) >= 1.4 * nominal)


def test_a_non_finite_action_is_no_torque_and_keeps_the_state_finite():
    env, params = adapter.make(random_initial_attitude=True)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    bad = env.step(jax.random.PRNGKey(1), state, jnp.array([jnp.nan, jnp.inf, -jnp.inf]))
    zero = env.step(jax.random.PRNGKey(1), state, jnp.array([0.0, 0.0, 0.0]))
    chex.assert_trees_all_equal(bad, zero)
    chex.assert_tree_all_finite(bad[:3])


def test_episode_length_is_the_settings_and_another_is_refused():
    env, params = adapter.make(**SHORT)
    assert params.max_steps_in_episode == EPISODE_STEPS
    with pytest.raises(ValueError, match="max_steps_in_episode must be the env's"):
        env.reset(jax.random.PRNGKey(0), params.replace(max_steps_in_episode=7))
    with pytest.raises(ValueError, match="either env or settings"):
        adapter.make(adapter.make()[0].core, nonlinear=False)


def test_batched_steps_compile_once():
    env, params = adapter.make(**SHORT)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(keys, states, actions):
        return jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, states, actions, params)

    _, states = jax.vmap(env.reset, in_axes=(0, None))(_keys(0, 8), params)
    for key in _keys(1, 2 * EPISODE_STEPS):
        _, states, reward, *_ = step(jax.random.split(key, 8), states, jnp.zeros((8, 3)))
    assert reward.shape == (8,)


def test_gymnax_wrappers_log_the_paper_return_of_each_episode():
    env, params = adapter.make(**SHORT) if GYMNAX_1 else adapter.make_legacy(**SHORT)
    wrapped = LogWrapper(FlattenObservationWrapper(env))
    obs, state = wrapped.reset(jax.random.PRNGKey(0), params)
    assert obs.shape == (6,) and wrapped.observation_space(params).shape == (6,)
    first = state.env_state
    held = _wrapped_angles(np.asarray(first.core.reference) - np.asarray(first.core.x))
    for key in _keys(1, EPISODE_STEPS):
        out = wrapped.step(key, state, jnp.zeros(3), params)
        state, info = out[1], out[-1]
    assert bool(info["returned_episode"])
    expected = EPISODE_STEPS * _paper_reward(held, np.zeros(3))
    np.testing.assert_allclose(info["returned_episode_returns"], expected, rtol=1e-5)
    np.testing.assert_array_equal(info["returned_episode_lengths"], EPISODE_STEPS)


def test_rejax_ppo_trains_on_the_legacy_step():
    """rejax's PPO with its own networks: 32 k steps raise its evaluation return by a third (about -16 to -10)."""
    rejax = pytest.importorskip("rejax")
    env, params = adapter.make_legacy()
    algo = rejax.PPO.create(
        env=env,
        env_params=params,
        total_timesteps=32768,
        eval_freq=8192,
        num_envs=16,
        num_steps=128,
        num_epochs=4,
        learning_rate=1e-3,
    )
    _, (lengths, returns) = jax.jit(algo.train)(jax.random.PRNGKey(0))
    assert returns.shape == (5, 128) and np.all((np.asarray(lengths) >= 1) & (np.asarray(lengths) <= 250))
    start, end = np.asarray(returns).mean(1)[[0, -1]]
    assert end > start + abs(start) / 3, (start, end)


def test_rejax_sac_trains_on_the_training_env():
    """rejax's SAC with its own networks, no soft-limit termination: 32 k steps raise its return (about -94 to -80)."""
    rejax = pytest.importorskip("rejax")
    env, params = adapter.make_legacy(terminate_on_soft_limit=False, random_initial_attitude=True)
    algo = rejax.SAC.create(
        env=env, env_params=params, total_timesteps=32768, eval_freq=8192, num_envs=16, fill_buffer=2048
    )
    _, (lengths, returns) = jax.jit(algo.train)(jax.random.PRNGKey(0))
    assert returns.shape == (5, 128) and np.all(np.asarray(lengths) == 250), "no termination: every episode is whole"
    start, end = np.asarray(returns).mean(1)[[0, -1]]
    assert end > start + abs(start) / 10, (start, end)
