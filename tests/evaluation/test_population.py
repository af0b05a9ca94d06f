"""Many policies of one network in one program: each member's episode as if it ran alone, the same episodes for all."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax import evaluation, stateless
from quadsim_jax.variants import PAPER_INITIAL_STATE, PAPER_REFERENCE

SHORT = {"t_end": 0.5}
PD = jnp.array([[0.8, 0.1, 0, 0, 0, 0], [0, 0, 0.8, 0.1, 0, 0], [0, 0, 0, 0, 0.8, 0.1]])


def _linear(gain):
    return stateless(lambda obs: jnp.clip(gain @ obs, -1.0, 1.0))


def test_each_member_runs_its_own_episode():
    gains = jnp.stack([jnp.zeros((3, 6)), PD, 2.0 * PD])
    variants = ("linear-deterministic", "nonlinear-stochastic")
    population = evaluation.evaluate_population(_linear, gains, variants=variants, env_kwargs=SHORT, timing_repeats=1)
    reward = population["linear-deterministic"].metrics["total_reward"]
    assert reward.shape == (3,)
    e0 = np.array(PAPER_REFERENCE) - np.array(PAPER_INITIAL_STATE)  # no torque: the error stays e0 (closed form)
    q = np.array([200, 1, 200, 1, 200, 1]) / np.array([np.pi, 35, np.pi, 35, np.pi, 35]) ** 2
    assert reward[0] == pytest.approx(-25 * (e0 @ (q * e0)) / 633.0, rel=1e-5)
    for i in (1, 2):
        alone = evaluation.evaluate(_linear(gains[i]), variants=variants, env_kwargs=SHORT, timing_repeats=1)
        mine = evaluation.members(population)[i]
        for variant in variants:
            for name in ("total_reward", "overshoot", "steady_state_error"):
                np.testing.assert_allclose(mine[variant].metrics[name], alone[variant].metrics[name], rtol=1e-5)
    assert reward[2] != pytest.approx(reward[1], rel=1e-3)


def test_robust_members_share_their_episodes():
    gains = jnp.stack([PD, PD, 2.0 * PD])
    runs = evaluation.evaluate_robust_population(_linear, gains, jax.random.PRNGKey(3), 4, env_kwargs=SHORT)
    reward = runs["nonlinear-stochastic"].metrics["total_reward"]
    assert reward.shape == (3, 4) and np.all(np.isfinite(reward))
    np.testing.assert_array_equal(reward[0], reward[1])  # identical policies, identical (paired) episodes
    alone = evaluation.evaluate_robust(_linear(2.0 * PD), jax.random.PRNGKey(3), 4, env_kwargs=SHORT)
    np.testing.assert_allclose(reward[2], alone["nonlinear-stochastic"].metrics["total_reward"], rtol=1e-5)
    assert len(set(np.round(reward[0], 6))) == 4  # four different episodes


def test_unstacked_params_are_refused():
    with pytest.raises(ValueError, match="stacked"):
        evaluation.evaluate_population(_linear, {"a": jnp.zeros((2, 3, 6)), "b": jnp.zeros((3, 3, 6))})


def test_params_of_the_same_shapes_run_the_kept_programs():
    """A population evaluated again with the same `policy_of` (as the trainers do after compiling the paper's test
    during training) is not traced again, and gives its own params' episodes."""
    traces = []

    def policy_of(gain):
        traces.append(gain.shape)
        return _linear(gain)

    variants = ("linear-deterministic",)
    evaluation.evaluate_population(
        policy_of, jnp.stack([jnp.zeros((3, 6)), PD]), variants=variants, env_kwargs=SHORT, timing_repeats=1
    )
    traced = len(traces)
    again = evaluation.evaluate_population(
        policy_of, jnp.stack([PD, 2.0 * PD]), variants=variants, env_kwargs=SHORT, timing_repeats=1
    )
    assert len(traces) == traced
    alone = evaluation.evaluate(_linear(2.0 * PD), variants=variants, env_kwargs=SHORT, timing_repeats=1)
    np.testing.assert_allclose(
        evaluation.members(again)[1][variants[0]].metrics["total_reward"],
        alone[variants[0]].metrics["total_reward"],
        rtol=1e-5,
    )
    evaluation.evaluate_population(policy_of, jnp.stack([PD] * 3), variants=variants, env_kwargs=SHORT)
    assert len(traces) > traced  # other shapes: a program of their own
