"""The purejaxrl-style PPO client of the gymnax adapter: its normaliser against numpy, and a short run that learns."""

import jax
import numpy as np
import pytest

pytest.importorskip("gymnax")

from benchmarks import gymnax_trainers, purejaxrl_ppo  # noqa: E402


def test_normalizer_is_the_running_mean_and_variance_of_every_batch():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 6)).astype(np.float32) for n in (5, 17, 64)]
    norm = purejaxrl_ppo.Normalizer(np.zeros(6, np.float32), np.ones(6, np.float32), np.float32(0.0))
    for batch in batches:
        norm = norm.update(batch)
    stacked = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean, stacked.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.var, stacked.var(0), rtol=1e-4)
    np.testing.assert_allclose(norm(stacked), (stacked - stacked.mean(0)) / stacked.std(0), atol=1e-3)


def test_a_short_run_of_two_seeds_at_once_learns():
    config = purejaxrl_ppo.Config(total_timesteps=131072, num_envs=64, num_steps=32)
    train, network = purejaxrl_ppo.make_train(config)
    params, norm, returns = jax.vmap(train)(jax.random.split(jax.random.PRNGKey(0), 2))
    returns = np.asarray(returns)
    assert returns.shape == (2, config.num_updates) and np.all(np.isfinite(returns))
    completed = returns[:, returns.min(0) < 0]  # updates after every seed finished an episode
    assert np.all(completed[:, -1] > completed[:, 0] + abs(completed[:, 0]) / 3), completed[:, [0, -1]]
    action = purejaxrl_ppo.policy(network, jax.tree.map(lambda x: x[0], params), jax.tree.map(lambda x: x[0], norm))
    assert np.all(np.abs(np.asarray(action.apply((), np.ones(6, np.float32))[0])) <= 1.0)


def test_the_cli_refuses_a_single_seed():
    with pytest.raises(SystemExit):
        gymnax_trainers.main(["--seeds", "1"])


def test_the_cli_names_the_clients_it_knows():
    with pytest.raises(SystemExit):
        gymnax_trainers.main(["--clients", "rejax_ppo,dqn"])


@pytest.mark.slow
def test_rejax_ppo_at_its_defaults_learns_on_the_training_ready_env():
    """rejax's evaluation return (its stochastic policy) and each seed's mean action on the paper's test, against
    the untrained policy's evaluation and the zero action's paper-test reward (-16.4)."""
    rejax = pytest.importorskip("rejax")
    from quadsim_jax.adapters import gymnax as gymnax_adapter
    from quadsim_jax.evaluation import paper
    from quadsim_jax.rollout import stateless

    env, params = gymnax_adapter.make_legacy(**gymnax_trainers.READY)
    steps = 262_144
    algo = rejax.PPO.create(env=env, env_params=params, total_timesteps=steps, eval_freq=steps // 2, num_envs=64)
    states, (_, returns) = jax.jit(jax.vmap(algo.train))(jax.random.split(jax.random.PRNGKey(0), 2))
    returns = np.asarray(returns).mean(axis=2)  # (seeds, evaluations): the untrained policy's first
    assert np.all(returns[:, -1] > returns[:, 0] / 3), returns
    policy_of = lambda state: gymnax_adapter.rejax_policy(algo, state)  # noqa: E731
    rewards = gymnax_trainers._paper_rewards(policy_of, states, gymnax_trainers.READY)
    zero = paper.evaluate(stateless(lambda obs: 0.0 * obs[:3]), variants=(gymnax_trainers.VARIANT,), timing_repeats=1)
    assert float(zero[gymnax_trainers.VARIANT].metrics["total_reward"]) < -10
    assert np.all(rewards > -3.0), rewards


def test_the_rejax_recipe_is_the_training_ready_env_and_rejax_create_keywords():
    rejax = pytest.importorskip("rejax")
    from quadsim_jax.adapters import gymnax as gymnax_adapter

    env, params, kwargs, key = gymnax_adapter.rejax_config("ppo", seed=3)
    config = env.core.config
    assert (config.observation_scale, config.terminate_on_soft_limit, config.random_initial_attitude) == (
        "limits",
        False,
        True,
    )
    assert params.max_steps_in_episode == 250 and np.array_equal(np.asarray(key), np.asarray(jax.random.PRNGKey(3)))
    algo = rejax.PPO.create(env=env, env_params=params, **kwargs)
    assert (algo.total_timesteps, algo.max_grad_norm) == (1_000_000, 0.5)
    with pytest.raises(ValueError, match="algo must be one of \\('ppo',\\)"):
        gymnax_adapter.rejax_config("dqn")


@pytest.mark.slow
def test_the_rejax_recipe_short_run_improves_on_the_untrained_policy():
    pytest.importorskip("rejax")
    rewards, _ = gymnax_trainers.train_rejax_recipe("ppo", 262_144, 2)
    assert rewards.shape == (2,) and np.all(rewards > -2.5), rewards  # the zero action: -16.4; LQR -0.928
