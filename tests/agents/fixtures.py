"""What several test modules of the agents build: tiny trainer configs, tiny networks and random checkpoint params."""

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics, specs

from quadsim_jax.agents import apg, checkpoint, networks, ppo, sac
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.agents.types import AgentParams

TRAIN_ENV = {"random_initial_attitude": True, "terminate_on_soft_limit": False, "t_end": 1.0}
TRAINERS = {
    "ppo": (
        ppo,
        RunConfig.default("ppo").replace(
            trainer=dict(
                num_timesteps=16 * 4 * 8 * 6, num_envs=16, batch_size=16, num_minibatches=4, unroll_length=8,
                num_updates_per_batch=2, num_evals=4,
            ),
            network={"policy_hidden_layer_sizes": (8,), "value_hidden_layer_sizes": (16, 16)},
            env=TRAIN_ENV,
        ),
    ),
    "sac": (
        sac,
        RunConfig.default("sac").replace(
            trainer=dict(
                num_timesteps=256 + 16 * 600, num_envs=16, min_replay_size=256, batch_size=64,
                grad_updates_per_step=4, learning_rate=3e-3, num_evals=4,
            ),
            network={"hidden_layer_sizes": (16, 16), "per_axis_critic": False},
            env=TRAIN_ENV,
        ),
    ),
    "apg": (
        apg,
        RunConfig.default("apg").replace(
            trainer=dict(num_timesteps=16 * 16 * 60, num_envs=16, horizon_length=16, num_evals=4, learning_rate=1e-2),
            network={"hidden_layer_sizes": (8, 8)},
            env=TRAIN_ENV,
        ),
    ),
}  # fmt: skip

PLAIN = {
    "odd_policy": False,
    "per_axis_policy": False,
}  # brax's own policy, which `test_checkpoint._reference_actions` restates
CONFIGS = {
    "ppo": RunConfig.default("ppo").replace(
        network={"policy_hidden_layer_sizes": (8, 8), "value_hidden_layer_sizes": (8,), **PLAIN}
    ),
    "sac": RunConfig.default("sac").replace(network={"hidden_layer_sizes": (8, 8), "per_axis_critic": False, **PLAIN}),
    "apg": RunConfig.default("apg").replace(network={"hidden_layer_sizes": (8,), **PLAIN}, trainer={"num_envs": 8}),
}


def random_params(algo, key, config=None):
    """Random networks (of `config`, default `CONFIGS[algo]`) and a normaliser fitted to shifted, scaled data (so
    normalisation matters)."""
    kwargs = networks.factory_kwargs((config or CONFIGS[algo]).network)
    factory = checkpoint.network_factory(algo, **kwargs)
    networks_ = factory(6, 3, preprocess_observations_fn=running_statistics.normalize)
    k_pol, k_val, k_data = jax.random.split(key, 3)
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    data = 3.0 + 2.0 * jax.random.normal(k_data, (512, 6))
    normaliser = running_statistics.update(normaliser, data)
    policy = networks_.policy_network.init(k_pol)
    if algo == "ppo":
        return networks_, AgentParams(normaliser, policy, networks_.value_network.init(k_val))
    return networks_, AgentParams(normaliser, policy)
