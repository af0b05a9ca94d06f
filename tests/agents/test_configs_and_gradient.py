"""The trainers' configs refuse bad fields by name; APG's gradient through the simulator is the true one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax import make_paper_eval, rollout, stateless
from quadsim_jax.agents.configs import APGConfig, PPOConfig, PPONetworkConfig, SACConfig


def test_the_simulator_gradient_matches_central_differences():
    """d(total reward)/d(gains) of a 40-step nonlinear episode under `a = tanh(kp e + kd de)`, float64."""
    with jax.enable_x64(True):
        env = make_paper_eval(nonlinear=True, stochastic=False)

        def total_reward(gains):
            def policy(obs):
                return jnp.tanh(gains[0] * obs[0::2] + gains[1] * obs[1::2])

            return jnp.sum(rollout(env, stateless(policy), jax.random.PRNGKey(0), num_steps=40)[0].reward)

        gains = jnp.array([0.8, 0.15])
        grad = jax.grad(total_reward)(gains)
        h = 1e-6
        central = [(total_reward(gains + h * e) - total_reward(gains - h * e)) / (2 * h) for e in jnp.eye(2)]
        np.testing.assert_allclose(grad, central, rtol=1e-6)
        assert np.all(np.abs(grad) > 1e-3)  # a gradient worth following, not a flat spot


@pytest.mark.parametrize(
    "config, field",
    [
        (APGConfig(num_envs=0), "num_envs"),
        (APGConfig(learning_rate=0.0), "learning_rate"),
        (APGConfig(schedule_decay=1.5), "schedule_decay"),
        (APGConfig(adam_b2=0.0), "adam_b2"),
        (SACConfig(tau=0.0), "tau"),
        (SACConfig(discounting=1.5), "discounting"),
        (SACConfig(reward_scaling=-1.0), "reward_scaling"),
        (SACConfig(num_timesteps=500_000, min_replay_size=600_000), "min_replay_size"),
        (SACConfig(max_replay_size=100), "max_replay_size"),
        (SACConfig(grad_updates_per_step=0), "grad_updates_per_step"),
        (SACConfig(target_entropy=float("nan")), "target_entropy"),
        (SACConfig(final_learning_rate=0.0), "final_learning_rate"),
        (PPOConfig(final_learning_rate=1.5), "final_learning_rate"),
        (PPOConfig(final_learning_rate=0.5, learning_rate_schedule="ADAPTIVE_KL"), "final_learning_rate must be 1"),
        (PPOConfig(learning_rate_warmup=0.1, learning_rate_schedule="ADAPTIVE_KL"), "learning_rate_warmup must be 0"),
        (SACConfig(learning_rate_warmup=1.0), "learning_rate_warmup"),
        (PPOConfig(learning_rate_warmup=-0.1), "learning_rate_warmup"),
        (PPOConfig(normalizer_freeze_after=0.0), r"normalizer_freeze_after must be in \(0, 1\]"),
        (PPOConfig(target_kl=-0.01), "target_kl must be >= 0"),
    ],
)
def test_configs_refuse_bad_fields_by_name(config, field):
    with pytest.raises(ValueError, match=field):
        config.validate(1)


@pytest.mark.parametrize(
    "network, field",
    [
        (PPONetworkConfig(policy_output_init_scale=0.0), "policy_output_init_scale must be positive"),
        (PPONetworkConfig(policy_output_init_scale=float("inf")), "policy_output_init_scale must be positive"),
        (PPONetworkConfig(init_noise_std=-0.3), "init_noise_std must be positive"),
        (PPONetworkConfig(policy_min_std=0.0), "policy_min_std must be positive"),
    ],
)
def test_network_configs_refuse_bad_fields_by_name(network, field):
    with pytest.raises(ValueError, match=field):
        network.validate()


def test_configs_refuse_batches_that_do_not_split_over_the_devices():
    with pytest.raises(ValueError, match="num_envs must be a multiple of the 2 devices"):
        APGConfig(num_envs=3).validate(2)
    with pytest.raises(ValueError, match=r"batch_size \* grad_updates_per_step must be a multiple of the 2 devices"):
        SACConfig(batch_size=3, grad_updates_per_step=1).validate(2)


def test_sac_schedule_counts_the_prefill_as_brax_does():
    config = SACConfig(num_timesteps=10_000, num_envs=128, min_replay_size=1000, num_evals=3)
    assert config.prefill_steps == 8 * 128  # ceil(1000 / 128) steps of every env
    assert config.updates_per_eval == -(-(10_000 - 1024) // (2 * 128))
    assert config.total_steps == 1024 + 2 * config.updates_per_eval * 128 >= 10_000
    assert config.replay_capacity == config.total_steps  # never more than the run collects
