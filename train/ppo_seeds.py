"""PPO on several independent seeds in one program: brax's PPO update (its networks, loss, normaliser and
rollout code) written as a pure step function and vmapped over seeds, so N seeds cost one compilation.

Each seed has its own networks, optimiser, observation normaliser, envs and key; nothing is shared but the
program. The update follows `brax.training.agents.ppo.train`: rollouts of `unroll_length` steps from
`num_envs` envs, the normaliser updated on the batch, then `num_updates_per_batch` epochs of SGD over
`num_minibatches` shuffled minibatches.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from quadsim_jax import checkpoint
from quadsim_jax.brax_env import BraxQuadSimEnv, quiet_import, wrap_for_training
from quadsim_jax.rollout import rollout, stateless

acting = quiet_import("brax.training.acting")
running_statistics = quiet_import("brax.training.acme.running_statistics")
specs = quiet_import("brax.training.acme.specs")
ppo_losses = quiet_import("brax.training.agents.ppo.losses")
ppo_networks = quiet_import("brax.training.agents.ppo.networks")


@struct.dataclass
class SeedState:
    """One seed's learner and envs."""

    optimizer_state: Any
    params: Any  # ppo_losses.PPONetworkParams
    normalizer_params: Any
    env_state: Any
    key: jax.Array
    env_steps: jax.Array


def make_trainer(env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv, hyper: dict[str, Any], network_kwargs: dict):
    """`(init(key) -> SeedState, epoch(states, num_steps) -> (states, metrics), evaluate(states) -> rewards)`.

    `epoch` and `evaluate` act on states stacked over seeds (vmapped) and are jitted.
    """
    wrapped = wrap_for_training(env, env.episode_length)
    normalize = running_statistics.normalize if hyper["normalize_observations"] else (lambda x, y: x)
    network = checkpoint.network_factory("ppo", **network_kwargs)(
        env.observation_size, env.action_size, preprocess_observations_fn=normalize
    )
    make_policy = ppo_networks.make_inference_fn(network)
    clip = [optax.clip_by_global_norm(hyper["max_grad_norm"])] if hyper["max_grad_norm"] else []
    optimizer = optax.chain(*clip, optax.adam(hyper["learning_rate"]))
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=network,
        entropy_cost=hyper["entropy_cost"],
        discounting=hyper["discounting"],
        reward_scaling=hyper["reward_scaling"],
        gae_lambda=hyper["gae_lambda"],
        clipping_epsilon=hyper["clipping_epsilon"],
        normalize_advantage=True,
    )
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    num_envs, unroll = hyper["num_envs"], hyper["unroll_length"]
    num_minibatches = hyper["num_minibatches"]
    unrolls_per_step = hyper["batch_size"] * num_minibatches // num_envs
    steps_per_update = hyper["batch_size"] * num_minibatches * unroll

    def init(key: jax.Array) -> SeedState:
        k_policy, k_value, k_env, key = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(
            policy=network.policy_network.init(k_policy), value=network.value_network.init(k_value)
        )
        normalizer = running_statistics.init_state(specs.Array((env.observation_size,), jnp.dtype("float32")))
        return SeedState(
            optimizer_state=optimizer.init(params),
            params=params,
            normalizer_params=normalizer,
            env_state=wrapped.reset(jax.random.split(k_env, num_envs)),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
        )

    def minibatch_step(carry, data, normalizer):
        optimizer_state, params, key = carry
        key, k_loss = jax.random.split(key)
        (_, metrics), grads = grad_fn(params, normalizer, data, k_loss)
        updates, optimizer_state = optimizer.update(grads, optimizer_state, params)
        return (optimizer_state, optax.apply_updates(params, updates), key), metrics

    def sgd_epoch(carry, _, data, normalizer):
        optimizer_state, params, key = carry
        key, k_perm, k_grad = jax.random.split(key, 3)
        shuffled = jax.tree.map(
            lambda x: jnp.reshape(jax.random.permutation(k_perm, x), (num_minibatches, -1) + x.shape[1:]), data
        )
        step = functools.partial(minibatch_step, normalizer=normalizer)
        (optimizer_state, params, _), metrics = jax.lax.scan(step, (optimizer_state, params, k_grad), shuffled)
        return (optimizer_state, params, key), metrics

    def training_step(state: SeedState, _):
        key, k_sgd, k_unroll = jax.random.split(state.key, 3)
        policy = make_policy((state.normalizer_params, state.params.policy))

        def unroll_once(carry, _):
            env_state, k = carry
            k, k_next = jax.random.split(k)
            env_state, data = acting.generate_unroll(wrapped, env_state, policy, k, unroll, extra_fields=("truncation",))
            return (env_state, k_next), data

        (env_state, _), data = jax.lax.scan(unroll_once, (state.env_state, k_unroll), None, length=unrolls_per_step)
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree.map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
        normalizer = state.normalizer_params
        if hyper["normalize_observations"]:
            normalizer = running_statistics.update(normalizer, data.observation)
        epoch = functools.partial(sgd_epoch, data=data, normalizer=normalizer)
        (optimizer_state, params, _), metrics = jax.lax.scan(
            epoch, (state.optimizer_state, state.params, k_sgd), None, length=hyper["num_updates_per_batch"]
        )
        new = state.replace(
            optimizer_state=optimizer_state,
            params=params,
            normalizer_params=normalizer,
            env_state=env_state,
            key=key,
            env_steps=state.env_steps + steps_per_update,
        )
        return new, jax.tree.map(jnp.mean, metrics)

    @functools.partial(jax.jit, static_argnums=1, donate_argnums=0)
    def epoch(states: SeedState, num_steps: int):
        def one_seed(state):
            state, metrics = jax.lax.scan(training_step, state, None, length=num_steps)
            return state, jax.tree.map(jnp.mean, metrics)

        return jax.vmap(one_seed)(states)

    eval_core = eval_env.core

    @jax.jit
    def evaluate(states: SeedState) -> jax.Array:
        def one_seed(state):
            act = make_policy((state.normalizer_params, state.params.policy), deterministic=True)
            key = jax.random.PRNGKey(0)
            return rollout(eval_core, stateless(lambda obs: act(obs, key)[0]), key)[0].total_reward

        return jax.vmap(one_seed)(states)

    return init, epoch, evaluate, steps_per_update


def train(
    env: BraxQuadSimEnv,
    eval_env: BraxQuadSimEnv,
    hyper: dict[str, Any],
    network_kwargs: dict,
    seeds: list[int],
    progress: Callable[[int, dict[str, Any]], None],
) -> list[tuple]:
    """Trains `seeds` at once; calls `progress(step, {"eval/episode_reward": per-seed rewards, ...})`."""
    init, epoch, evaluate, steps_per_update = make_trainer(env, eval_env, hyper, network_kwargs)
    states = jax.jit(jax.vmap(init))(jnp.stack([jax.random.PRNGKey(s) for s in seeds]))
    updates = -(-hyper["num_timesteps"] // steps_per_update)
    evals = max(hyper["num_evals"] - 1, 1)
    chunk = -(-updates // evals)
    progress(0, {"eval/episode_reward": evaluate(states)})
    done = 0
    for _ in range(-(-updates // chunk)):
        start = time.perf_counter()
        states, metrics = epoch(states, chunk)
        rewards = jax.block_until_ready(evaluate(states))
        done += chunk
        sps = chunk * steps_per_update * len(seeds) / (time.perf_counter() - start)
        progress(done * steps_per_update, {"eval/episode_reward": rewards, "training/sps": sps, **metrics})
    return [
        (
            jax.tree.map(lambda x: x[i], states.normalizer_params),
            jax.tree.map(lambda x: x[i], states.params.policy),
            jax.tree.map(lambda x: x[i], states.params.value),
        )
        for i in range(len(seeds))
    ]
