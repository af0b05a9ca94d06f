"""Soft actor-critic for one or many seeds in one program, after brax's `sac.train`.

brax's SAC update (its losses, gradient updates, replay buffer and observation normaliser) as pure functions
(`make_trainer`), composed into one jittable, vmappable `train(key)` (`make_train`) and driven over seeds and
devices by `quadsim_jax.agents.driver` (`train`). `init` fills each seed's replay buffer with
`min_replay_size` transitions of the initial policy; each update then steps every env once under the sampled
policy, updates the normaliser, stores the transitions and takes `grad_updates_per_step` gradient steps on
uniformly sampled minibatches (temperature, critic, actor, then the Polyak target), gradients averaged over
devices. Each device keeps the replay buffer of its own envs (`quadsim_jax.agents.replay`). Checkpoint params
are `(normalizer, policy)`, as
brax's.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from quadsim_jax import _brax_compat  # noqa: F401  (imported before brax)
from quadsim_jax.agents import driver, replay
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.agents.types import DEVICE_AXIS, AgentParams, Trainer

# isort: split
from brax.training import acting, gradients, types
from brax.training.acme import running_statistics, specs
from brax.training.agents.sac import losses as sac_losses
from brax.training.agents.sac import networks as sac_networks


@struct.dataclass
class TrainState:
    """One seed's learner, its share of the envs and its replay buffer on one device."""

    policy_params: Any
    q_params: Any
    target_q_params: Any
    log_alpha: jax.Array  # () temperature, as its log
    policy_optimizer_state: Any
    q_optimizer_state: Any
    alpha_optimizer_state: Any
    normalizer_params: running_statistics.RunningStatisticsState
    env_state: Any  # brax State of (num_envs / devices,) envs
    buffer_state: replay.ReplayState  # this device's envs' last (replay_capacity / devices,) transitions
    key: jax.Array


def make_trainer(run_config: RunConfig, devices: int = 1) -> Trainer:
    """The SAC update of `run_config`, its envs split over `devices` devices."""
    env, eval_env, wrapped, network = driver.setup(run_config, devices)
    config = run_config.trainer
    make_policy = sac_networks.make_inference_fn(network)
    alpha_optimizer = optax.adam(config.alpha_learning_rate)
    learning_rate = driver.learning_rate_schedule(config)
    policy_optimizer = optax.adam(learning_rate)
    q_optimizer = optax.adam(learning_rate)
    _, critic_loss, actor_loss = sac_losses.make_losses(
        network, config.reward_scaling, config.discounting, env.action_size
    )
    alpha_loss = temperature_loss(network, config.target_entropy)
    alpha_update = gradients.gradient_update_fn(alpha_loss, alpha_optimizer, pmap_axis_name=DEVICE_AXIS)
    critic_update = gradients.gradient_update_fn(critic_loss, q_optimizer, pmap_axis_name=DEVICE_AXIS)
    actor_update = gradients.gradient_update_fn(actor_loss, policy_optimizer, pmap_axis_name=DEVICE_AXIS)
    local_envs = config.num_envs // devices
    observation = jnp.zeros((env.observation_size,))
    capacity = max(config.replay_capacity // devices // local_envs, 1) * local_envs
    replay_buffer = replay.RingBuffer(
        types.Transition(
            observation=observation,
            action=jnp.zeros((env.action_size,)),
            reward=jnp.zeros(()),
            discount=jnp.zeros(()),
            next_observation=observation,
            extras={"state_extras": {"truncation": jnp.zeros(())}, "policy_extras": {}},
        ),
        capacity=capacity,
        batch=local_envs,
        sample_size=config.batch_size * config.grad_updates_per_step // devices,
    )

    def collect(state: TrainState, key: jax.Array) -> TrainState:
        policy = make_policy((state.normalizer_params, state.policy_params))
        env_state, transitions = acting.actor_step(wrapped, state.env_state, policy, key, extra_fields=("truncation",))
        normalizer = state.normalizer_params
        if config.normalize_observations:
            normalizer = running_statistics.update(normalizer, transitions.observation, pmap_axis_name=DEVICE_AXIS)
        buffer_state = replay_buffer.insert(state.buffer_state, transitions)
        return state.replace(normalizer_params=normalizer, env_state=env_state, buffer_state=buffer_state)

    def init(key: jax.Array, device: jax.Array, initial: AgentParams | None = None) -> TrainState:
        k_policy, k_q, k_env, k_prefill, k_train = jax.random.split(key, 5)
        policy_params = network.policy_network.init(k_policy)
        normalizer = running_statistics.init_state(specs.Array(observation.shape, jnp.dtype("float32")))
        if initial is not None:  # a checkpoint's (normalizer, policy); the critic starts afresh, as brax's
            normalizer, policy_params = initial.normalizer, initial.policy
        q_params = network.q_network.init(k_q)
        log_alpha = jnp.zeros((), jnp.float32)
        state = TrainState(
            policy_params=policy_params,
            q_params=q_params,
            target_q_params=q_params,
            log_alpha=log_alpha,
            policy_optimizer_state=policy_optimizer.init(policy_params),
            q_optimizer_state=q_optimizer.init(q_params),
            alpha_optimizer_state=alpha_optimizer.init(log_alpha),
            normalizer_params=normalizer,
            env_state=wrapped.reset(jax.random.split(jax.random.fold_in(k_env, device), local_envs)),
            buffer_state=replay_buffer.init(),
            key=jax.random.fold_in(k_train, device),
        )
        prefill_keys = jax.random.split(jax.random.fold_in(k_prefill, device), config.prefill_steps // config.num_envs)
        return jax.lax.scan(lambda s, k: (collect(s, k), None), state, prefill_keys)[0]

    def sgd_step(state: TrainState, transitions: types.Transition, key: jax.Array):
        k_alpha, k_critic, k_actor = jax.random.split(key, 3)
        alpha_value, log_alpha, alpha_optimizer_state = alpha_update(
            state.log_alpha,
            state.policy_params,
            state.normalizer_params,
            transitions,
            k_alpha,
            optimizer_state=state.alpha_optimizer_state,
        )
        alpha = jnp.exp(state.log_alpha)
        critic_value, q_params, q_optimizer_state = critic_update(
            state.q_params,
            state.policy_params,
            state.normalizer_params,
            state.target_q_params,
            alpha,
            transitions,
            k_critic,
            optimizer_state=state.q_optimizer_state,
        )
        actor_value, policy_params, policy_optimizer_state = actor_update(
            state.policy_params,
            state.normalizer_params,
            state.q_params,
            alpha,
            transitions,
            k_actor,
            optimizer_state=state.policy_optimizer_state,
        )
        target = jax.tree.map(lambda t, q: t * (1 - config.tau) + q * config.tau, state.target_q_params, q_params)
        new = state.replace(
            policy_params=policy_params,
            q_params=q_params,
            target_q_params=target,
            log_alpha=log_alpha,
            policy_optimizer_state=policy_optimizer_state,
            q_optimizer_state=q_optimizer_state,
            alpha_optimizer_state=alpha_optimizer_state,
        )
        metrics = {
            "critic_loss": critic_value,
            "actor_loss": actor_value,
            "alpha_loss": alpha_value,
            "alpha": jnp.exp(log_alpha),
        }
        return new, metrics

    def update(state: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        key, k_collect, k_sample, k_sgd = jax.random.split(state.key, 4)
        state = collect(state, k_collect)
        transitions = replay_buffer.sample(state.buffer_state, k_sample)
        minibatches = jax.tree.map(
            lambda x: jnp.reshape(x, (config.grad_updates_per_step, -1) + x.shape[1:]), transitions
        )
        keys = jax.random.split(k_sgd, config.grad_updates_per_step)
        state, metrics = jax.lax.scan(lambda s, batch: sgd_step(s, *batch), state, (minibatches, keys))
        return state.replace(key=key), jax.tree.map(jnp.mean, metrics)

    def params(state: TrainState) -> AgentParams:
        return AgentParams(state.normalizer_params, state.policy_params)

    evaluate = driver.policy_evaluator(make_policy, params, eval_env, config)
    return Trainer(init=init, update=update, evaluate=evaluate, params=params)


def temperature_loss(network: sac_networks.SACNetworks, target_entropy: float):
    """SAC's temperature loss (Haarnoja et al. 2018, eq. 18) toward `target_entropy`, in brax's signature."""
    distribution = network.parametric_action_distribution

    def loss(log_alpha, policy_params, normalizer_params, transitions: types.Transition, key: jax.Array):
        dist_params = network.policy_network.apply(normalizer_params, policy_params, transitions.observation)
        log_prob = distribution.log_prob(dist_params, distribution.sample_no_postprocessing(dist_params, key))
        return jnp.mean(jnp.exp(log_alpha) * jax.lax.stop_gradient(-log_prob - target_entropy))

    return loss


make_train, train = driver.entry_points("sac", make_trainer)
