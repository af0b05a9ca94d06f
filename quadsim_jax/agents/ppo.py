"""PPO for one or many seeds in one program, after brax's `ppo.train` and purejaxrl's `make_train`.

brax's PPO update (its networks, loss, observation normaliser and rollout code) is written here as pure
functions: `make_trainer` returns them, `make_train` composes them into one jittable `train(key)` that can
be vmapped over seeds, and `train` drives them with `quadsim_jax.agents.driver`: seeds vmapped, each seed's
envs split over the local devices (gradients and normaliser statistics averaged over devices). Each seed has
its own networks, optimiser, normaliser, envs and key.

The update is brax's: rollouts of `unroll_length` steps from `num_envs` envs, the normaliser updated on the
batch, then `num_updates_per_batch` epochs of SGD over `num_minibatches` shuffled minibatches; with the
`ADAPTIVE_KL` schedule the learning rate follows the KL of each minibatch and the normaliser is updated
after SGD, as brax does. Two options of this package's own: `target_kl` skips an update's remaining minibatch
steps once one minibatch's KL to the rollout policy exceeds 1.5 times it (SB3's early stop), and
`normalizer_freeze_after` stops the normaliser learning after that share of the run.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from quadsim_jax import _brax_compat  # noqa: F401  (imported before brax)
from quadsim_jax.agents import driver
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.agents.types import DEVICE_AXIS, AgentParams, Trainer
from quadsim_jax.env import select

# isort: split
from brax.training import acting
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer

KL_STOP_FACTOR = 1.5  # SB3's: SGD stops once a minibatch's KL exceeds 1.5 * target_kl


@struct.dataclass
class TrainState:
    """One seed's learner and its share of the envs on one device."""

    optimizer_state: Any
    params: ppo_losses.PPONetworkParams
    normalizer_params: running_statistics.RunningStatisticsState
    env_state: Any  # brax State of (num_envs / devices,) envs
    key: jax.Array
    env_steps: jax.Array  # () int32 env steps of this seed, all devices together


def make_trainer(run_config: RunConfig, devices: int = 1) -> Trainer:
    """The PPO update of `run_config`, its envs split over `devices` devices."""
    env, eval_env, wrapped, network = driver.setup(run_config, devices)
    config = run_config.trainer
    make_policy = ppo_networks.make_inference_fn(network)
    adaptive_kl = config.learning_rate_schedule == "ADAPTIVE_KL"
    schedule = driver.learning_rate_schedule(config)
    decaying = callable(schedule)
    adam = optax.inject_hyperparams(optax.adam) if adaptive_kl or decaying else optax.adam
    clip = [optax.clip_by_global_norm(config.max_grad_norm)] if config.max_grad_norm else []
    optimizer = optax.chain(*clip, adam(learning_rate=schedule))
    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=network,
        entropy_cost=config.entropy_cost,
        discounting=config.discounting,
        reward_scaling=config.reward_scaling,
        gae_lambda=config.gae_lambda,
        clipping_epsilon=config.clipping_epsilon,
        normalize_advantage=True,
    )
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    local_envs = config.num_envs // devices
    unrolls = config.batch_size * config.num_minibatches // config.num_envs
    num_minibatches = config.num_minibatches

    freeze_step = int(config.normalizer_freeze_after * config.total_steps)

    def update_normalizer(normalizer, observation, env_steps):
        if not config.normalize_observations:
            return normalizer
        updated = running_statistics.update(normalizer, observation, pmap_axis_name=DEVICE_AXIS)
        if config.normalizer_freeze_after < 1.0:
            updated = select(env_steps < freeze_step, updated, normalizer)
        return updated

    def init(key: jax.Array, device: jax.Array, initial: AgentParams | None = None) -> TrainState:
        k_policy, k_value, k_env, k_train = jax.random.split(key, 4)
        if initial is None:
            normalizer = running_statistics.init_state(specs.Array((env.observation_size,), jnp.dtype("float32")))
            params = ppo_losses.PPONetworkParams(
                policy=network.policy_network.init(k_policy), value=network.value_network.init(k_value)
            )
        else:  # a checkpoint's (normalizer, policy, value)
            normalizer, policy, value = initial.normalizer, initial.policy, initial.value
            params = ppo_losses.PPONetworkParams(policy=policy, value=value)
        return TrainState(
            optimizer_state=optimizer.init(params),
            params=params,
            normalizer_params=normalizer,
            env_state=wrapped.reset(jax.random.split(jax.random.fold_in(k_env, device), local_envs)),
            key=jax.random.fold_in(k_train, device),
            env_steps=jnp.zeros((), jnp.int32),
        )

    def minibatch_step(carry, data, normalizer):
        optimizer_state, params, key, stopped = carry
        key, k_loss = jax.random.split(key)
        (_, metrics), grads = grad_fn(params, normalizer, data, k_loss)
        grads = jax.lax.pmean(grads, DEVICE_AXIS)
        if adaptive_kl or config.target_kl:
            kl_mean = jax.lax.pmean(metrics["kl_mean"], DEVICE_AXIS)
        if config.target_kl:  # SB3's early stop: this minibatch's step and the update's later ones are skipped
            stopped = stopped | (kl_mean > KL_STOP_FACTOR * config.target_kl)
        before = optimizer_state, params
        if adaptive_kl:
            optimizer_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
                optimizer_state,
                kl_mean,
                config.desired_kl,
                min_learning_rate=config.learning_rate_schedule_min_lr,
                max_learning_rate=config.learning_rate_schedule_max_lr,
            )
        updates, optimizer_state = optimizer.update(grads, optimizer_state, params)
        if decaying:  # the rate this step took
            lr = optimizer_state[-1].hyperparams["learning_rate"]
        elif not adaptive_kl:
            lr = jnp.asarray(config.learning_rate, jnp.float32)
        params = optax.apply_updates(params, updates)
        if config.target_kl:  # a skipped step leaves Adam's state, and so a schedule's count, as it was
            optimizer_state, params = select(stopped, before, (optimizer_state, params))
        metrics = {**metrics, "learning_rate": lr, "sgd_steps_taken": 1.0 - stopped.astype(jnp.float32)}
        return (optimizer_state, params, key, stopped), metrics

    def sgd_epoch(carry, _, data, normalizer):
        optimizer_state, params, key, stopped = carry
        key, k_perm, k_grad = jax.random.split(key, 3)
        shuffled = jax.tree.map(
            lambda x: jnp.reshape(jax.random.permutation(k_perm, x), (num_minibatches, -1) + x.shape[1:]), data
        )
        step = functools.partial(minibatch_step, normalizer=normalizer)
        (optimizer_state, params, _, stopped), metrics = jax.lax.scan(
            step, (optimizer_state, params, k_grad, stopped), shuffled
        )
        return (optimizer_state, params, key, stopped), metrics

    def update(state: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        key, k_sgd, k_unroll = jax.random.split(state.key, 3)
        policy = make_policy((state.normalizer_params, state.params.policy))

        def unroll_once(carry, _):
            env_state, k = carry
            k, k_next = jax.random.split(k)
            env_state, data = acting.generate_unroll(
                wrapped,
                env_state,
                policy,
                k,
                config.unroll_length,
                extra_fields=("truncation", "episode_metrics", "episode_done"),
            )
            return (env_state, k_next), data

        (env_state, _), data = jax.lax.scan(unroll_once, (state.env_state, k_unroll), None, length=unrolls)
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree.map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
        normalizer = state.normalizer_params
        if not adaptive_kl:
            normalizer = update_normalizer(normalizer, data.observation, state.env_steps)
        epoch = functools.partial(sgd_epoch, data=data, normalizer=normalizer)
        (optimizer_state, params, _, _), metrics = jax.lax.scan(
            epoch,
            (state.optimizer_state, state.params, k_sgd, jnp.zeros((), bool)),
            None,
            length=config.num_updates_per_batch,
        )
        if adaptive_kl:
            normalizer = update_normalizer(normalizer, data.observation, state.env_steps)
        extras = data.extras["state_extras"]
        ended = jax.lax.psum(jnp.sum(extras["episode_done"]), DEVICE_AXIS)
        returns = jax.lax.psum(jnp.sum(extras["episode_metrics"]["sum_reward"] * extras["episode_done"]), DEVICE_AXIS)
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics.update(episode_reward=returns / jnp.maximum(ended, 1.0), episodes=ended)
        new = state.replace(
            optimizer_state=optimizer_state,
            params=params,
            normalizer_params=normalizer,
            env_state=env_state,
            key=key,
            env_steps=state.env_steps + config.steps_per_update,
        )
        return new, metrics

    def params(state: TrainState) -> AgentParams:
        return AgentParams(state.normalizer_params, state.params.policy, state.params.value)

    evaluate = driver.policy_evaluator(make_policy, params, eval_env, config)
    return Trainer(init=init, update=update, evaluate=evaluate, params=params)


make_train, train = driver.entry_points("ppo", make_trainer)
