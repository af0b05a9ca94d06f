"""The JAX env against a plain numpy/scipy restatement of the paper's env, over whole episodes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import special

import quadsim_jax
from tests.paper_reference import SOFT, U_MAX, PaperQuadSim, wrap

VARIANTS = [(False, False), (True, False), (False, True), (True, True)]


def _noise(key, params):
    """The env's documented draw, restated: the words of `split(state.key, 7)[1:]` (the first is the next key)
    mapped to uniforms and through erfinv as `jax.random.normal` maps bits; process noise first."""
    words = np.asarray(jax.random.key_data(jax.random.split(key, 7)[1:])).reshape(-1)
    unit = ((words >> 9) | np.uint32(0x3F800000)).view(np.float32) - np.float32(1)
    low = np.nextafter(np.float32(-1), np.float32(0))
    uniform = np.maximum(low, unit * (np.float32(1) - low) + low)  # in float32, as the draw computes it
    z = np.sqrt(2.0) * special.erfinv(uniform.astype(np.float64))
    mean = np.concatenate([params.process_noise_mean, params.measurement_noise_mean])
    std = np.sqrt(np.concatenate([params.process_noise_var, params.measurement_noise_var]))
    noise = mean + std * z
    return noise[:6], noise[6:]


@pytest.mark.parametrize("nonlinear, stochastic", VARIANTS, ids=["lin-det", "nonlin-det", "lin-sto", "nonlin-sto"])
def test_episode_matches_paper_restatement(nonlinear, stochastic):
    with jax.enable_x64(True):
        env = quadsim_jax.make(nonlinear=nonlinear, stochastic=stochastic, terminate_on_soft_limit=False)
        state = env.reset(jax.random.key(7))
        assert np.all(np.asarray(state.reference[1::2]) == 0)
        reference_env = PaperQuadSim(nonlinear, np.zeros(6), np.asarray(state.reference))
        if not stochastic:
            np.testing.assert_allclose(np.asarray(state.obs), reference_env.observe(np.zeros(6)), atol=1e-12)
        step = jax.jit(env.step)
        rng = np.random.default_rng(0)
        gains = np.array([2.0, 0.4])
        rewards, reference_rewards = [], []
        for _ in range(env.config.episode_steps):
            obs = np.asarray(state.obs)
            action = np.clip(gains[0] * obs[::2] + gains[1] * obs[1::2] + 0.2 * rng.standard_normal(3), -1, 1)
            w, v = _noise(state.key, env.params) if stochastic else (np.zeros(6), np.zeros(6))
            state = step(state, jnp.asarray(action))
            reference_obs, reference_reward = reference_env.step(action, w, v)
            np.testing.assert_allclose(np.asarray(state.x), reference_env.x, atol=2e-6)
            np.testing.assert_allclose(wrap(np.asarray(state.obs) - reference_obs), 0.0, atol=2e-6)
            rewards.append(float(state.reward))
            reference_rewards.append(reference_reward)
        np.testing.assert_allclose(rewards, reference_rewards, rtol=1e-5, atol=1e-9)
        assert bool(state.truncated) and not bool(state.terminated)


@pytest.mark.parametrize("stochastic", [False, True], ids=["det", "sto"])
def test_observations_over_their_limits_are_the_papers_errors_over_pi_and_35_and_the_reward_is_the_papers(stochastic):
    with jax.enable_x64(True):
        settings = {"nonlinear": True, "stochastic": stochastic, "observation_scale": "limits"}
        env = quadsim_jax.make(**settings, terminate_on_soft_limit=False, random_initial_attitude=True)
        state = env.reset(jax.random.key(3))
        reference_env = PaperQuadSim(True, np.asarray(state.x), np.asarray(state.reference))
        if not stochastic:
            np.testing.assert_allclose(np.asarray(state.obs) * SOFT, reference_env.observe(np.zeros(6)), atol=1e-12)
        assert np.all(np.abs(np.asarray(state.obs)[::2]) <= 1.0)
        step = jax.jit(env.step)
        rng = np.random.default_rng(1)
        for _ in range(50):
            action = np.clip(rng.standard_normal(3), -1, 1)
            w, v = _noise(state.key, env.params) if stochastic else (np.zeros(6), np.zeros(6))
            state = step(state, jnp.asarray(action))
            reference_obs, reference_reward = reference_env.step(action, w, v)
            np.testing.assert_allclose(wrap(np.asarray(state.obs) * SOFT - reference_obs), 0.0, atol=2e-6)
            assert float(state.reward) == pytest.approx(reference_reward, rel=1e-5, abs=1e-9)


def test_torque_scaling_is_the_papers_u_max():
    env = quadsim_jax.make()
    np.testing.assert_allclose(np.asarray(env.params.u_max), U_MAX, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(env.params.u_max), [1.2568, 1.2568, 0.21449], rtol=1e-4)
    assert float(env.params.w_hover) == pytest.approx(323.9, abs=0.05)
