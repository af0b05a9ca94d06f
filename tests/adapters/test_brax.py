"""The brax adapter: episode bookkeeping, truncation vs termination, and auto-reset into new episodes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs import fast  # noqa: E402
from brax.envs.wrappers import training  # noqa: E402

from quadsim_jax.adapters.brax import make_brax_env, wrap_for_training
from quadsim_jax.config import make_params

NUM_ENVS = 4
EPISODE_STEPS = 5  # t_end = 0.1 s at 50 Hz


def _wrapped(**kwargs):
    env = make_brax_env(t_end=EPISODE_STEPS / 50.0, **kwargs)
    return env, wrap_for_training(env, episode_length=EPISODE_STEPS)


def _unroll(wrapped, steps, action=0.0, key=0):
    state = wrapped.reset(jax.random.split(jax.random.PRNGKey(key), NUM_ENVS))
    step = jax.jit(wrapped.step)
    states = [state]
    for _ in range(steps):
        state = step(state, jnp.full((NUM_ENVS, 3), action))
        states.append(state)
    return states


def test_reset_observation_is_wrapped_reference_error():
    _, wrapped = _wrapped(random_initial_attitude=True)
    state = _unroll(wrapped, 0)[0]
    core = state.pipeline_state
    error = np.asarray(core.reference) - np.asarray(core.x)
    error[:, ::2] = (error[:, ::2] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(np.asarray(state.obs), error, atol=1e-5)
    assert state.obs.shape == (NUM_ENVS, 6) and np.all(np.asarray(state.done) == 0)


def test_time_limit_is_truncation_and_draws_new_references():
    _, wrapped = _wrapped()
    states = _unroll(wrapped, 3 * EPISODE_STEPS)
    references = [np.asarray(s.pipeline_state.reference) for s in states]
    for k, state in enumerate(states[1:], start=1):
        ends = k % EPISODE_STEPS == 0
        np.testing.assert_array_equal(np.asarray(state.done), float(ends))
        np.testing.assert_array_equal(np.asarray(state.info["truncation"]), float(ends))
        np.testing.assert_array_equal(np.asarray(state.info["steps"]), float((k - 1) % EPISODE_STEPS + 1))
        np.testing.assert_array_equal(np.asarray(state.pipeline_state.step), 0 if ends else k % EPISODE_STEPS)
    firsts = [references[0], references[EPISODE_STEPS], references[2 * EPISODE_STEPS]]
    for a, b in zip(firsts, firsts[1:]):
        assert np.all(np.abs(a[:, ::2] - b[:, ::2]) > 1e-6), "each episode must draw a new reference"
    np.testing.assert_array_equal(references[1], references[0])
    assert np.all(np.abs(firsts[0][:, ::2]) <= np.pi)


def test_brax_default_wrapper_would_repeat_the_first_reference():
    env = make_brax_env(t_end=EPISODE_STEPS / 50.0)
    default = training.wrap(env, episode_length=EPISODE_STEPS)
    states = _unroll(default, EPISODE_STEPS)
    np.testing.assert_array_equal(
        np.asarray(states[-1].pipeline_state.reference), np.asarray(states[0].pipeline_state.reference)
    )


def test_final_obs_and_episode_return_of_a_truncated_episode():
    env, wrapped = _wrapped(random_initial_attitude=True)
    states = _unroll(wrapped, EPISODE_STEPS, action=0.0)
    last = states[-1]
    x0 = np.asarray(states[0].pipeline_state.x)
    reference = np.asarray(states[0].pipeline_state.reference)
    params = make_params()
    q = np.asarray(params.q_matrix_diag)
    normaliser = float(params.cost_normaliser)
    error = reference - x0  # no torque: the state stays put
    error[:, ::2] = (error[:, ::2] + np.pi) % (2 * np.pi) - np.pi
    per_step = -(error**2 @ q) / normaliser
    np.testing.assert_allclose(np.asarray(last.info["final_obs"]), error, atol=1e-5)
    np.testing.assert_allclose(
        np.asarray(last.info["episode_metrics"]["sum_reward"]), EPISODE_STEPS * per_step, rtol=1e-5
    )
    np.testing.assert_array_equal(np.asarray(last.info["episode_metrics"]["length"]), EPISODE_STEPS)
    assert not np.allclose(np.asarray(last.obs), error)


def test_soft_limit_is_termination_not_truncation():
    """Full roll torque from rest on the linear model: phidot = U1_max / Ixx * t passes 35 rad/s at step 30."""
    wrapped = wrap_for_training(make_brax_env(nonlinear=False, t_end=1.0))
    params = make_params()
    accel = float(params.u_max[0] / params.inertia[0])
    expected = int(np.ceil(35.0 / (accel * 0.02)))
    state = wrapped.reset(jax.random.split(jax.random.PRNGKey(1), NUM_ENVS))
    step = jax.jit(wrapped.step)
    action = jnp.tile(jnp.array([1.0, 0.0, 0.0]), (NUM_ENVS, 1))
    for k in range(1, expected + 1):
        state = step(state, action)
        if k < expected:
            assert np.all(np.asarray(state.done) == 0), k
    np.testing.assert_array_equal(np.asarray(state.done), 1.0)
    np.testing.assert_array_equal(np.asarray(state.info["truncation"]), 0.0)
    np.testing.assert_array_equal(np.asarray(state.pipeline_state.x), 0.0)


def test_wrapper_rejects_settings_it_cannot_honour():
    env = make_brax_env()
    with pytest.raises(ValueError, match="episode_length"):
        wrap_for_training(env, episode_length=100)
    with pytest.raises(ValueError, match="action_repeat"):
        wrap_for_training(env, episode_length=250, action_repeat=2)
    with pytest.raises(ValueError, match="randomization_fn"):
        wrap_for_training(env, randomization_fn=lambda sys: (sys, None))
    with pytest.raises(ValueError, match="BraxQuadSimEnv"):
        wrap_for_training(training.VmapWrapper(fast.Fast()))


def test_sizes_and_backend():
    env = make_brax_env()
    assert (env.observation_size, env.action_size, env.backend, env.episode_length) == (6, 3, "quadsim", 250)
