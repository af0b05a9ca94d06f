"""Analytic policy gradients through the differentiable simulator, for one or many seeds in one program.

brax's APG update as pure functions (`make_trainer`), composed into one jittable, vmappable `train(key)`
(`make_train`) and driven over seeds and devices by `quadsim_jax.agents.driver` (`train`). Each update rolls
every env `horizon_length` steps under the sampled (reparameterised) policy, differentiates the mean reward
through the RK5 steps, clips the gradient (global norm, then brax's elementwise clip at 1) and takes an Adam
step with brax's APG betas and an exponentially decaying learning rate; the observation normaliser is updated
on the horizon's observations afterwards. Envs carry over from one update to the next and auto-reset into
new episodes; no gradient crosses an update. Checkpoint params are `(normalizer, policy)`, as brax's.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from quadsim_jax import _brax_compat  # noqa: F401  (imported before brax)
from quadsim_jax.agents import driver
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.agents.types import DEVICE_AXIS, AgentParams, Trainer

# isort: split
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import networks as ppo_networks


@struct.dataclass
class TrainState:
    """One seed's learner and its share of the envs on one device."""

    optimizer_state: Any
    policy_params: Any
    normalizer_params: running_statistics.RunningStatisticsState
    env_state: Any  # brax State of (num_envs / devices,) envs
    key: jax.Array


def make_trainer(run_config: RunConfig, devices: int = 1) -> Trainer:
    """The APG update of `run_config`, its envs split over `devices` devices."""
    env, eval_env, wrapped, network = driver.setup(run_config, devices)
    config = run_config.trainer
    make_policy = ppo_networks.make_inference_fn(network)
    learning_rate = config.learning_rate
    if config.use_schedule:
        learning_rate = optax.exponential_decay(learning_rate, transition_steps=1, decay_rate=config.schedule_decay)
    optimizer = optax.chain(optax.clip(1.0), optax.adam(learning_rate, b1=config.adam_b1, b2=config.adam_b2))
    local_envs = config.num_envs // devices

    def init(key: jax.Array, device: jax.Array, initial: AgentParams | None = None) -> TrainState:
        k_policy, k_env, k_train = jax.random.split(key, 3)
        if initial is None:
            normalizer = running_statistics.init_state(specs.Array((env.observation_size,), jnp.dtype("float32")))
            policy_params = network.policy_network.init(k_policy)
        else:  # a checkpoint's (normalizer, policy)
            normalizer, policy_params = initial.normalizer, initial.policy
        return TrainState(
            optimizer_state=optimizer.init(policy_params),
            policy_params=policy_params,
            normalizer_params=normalizer,
            env_state=wrapped.reset(jax.random.split(jax.random.fold_in(k_env, device), local_envs)),
            key=jax.random.fold_in(k_train, device),
        )

    def horizon_loss(policy_params, normalizer_params, env_state, key):
        policy = make_policy((normalizer_params, policy_params))

        def env_step(state, k):
            nstate = wrapped.step(state, policy(state.obs, k)[0])
            return nstate, (nstate.reward, state.obs)

        env_state, (rewards, observations) = jax.lax.scan(
            env_step, env_state, jax.random.split(key, config.horizon_length)
        )
        return -jnp.mean(rewards), (observations, env_state)

    grad_fn = jax.value_and_grad(horizon_loss, has_aux=True)

    def update(state: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        key, k_loss = jax.random.split(state.key)
        (loss, (observations, env_state)), grads = grad_fn(
            state.policy_params, state.normalizer_params, state.env_state, k_loss
        )
        norm = optax.global_norm(grads)
        scale = jnp.where(norm < config.max_gradient_norm, 1.0, config.max_gradient_norm / norm)
        grads = jax.lax.pmean(jax.tree.map(lambda g: g * scale, grads), DEVICE_AXIS)
        updates, optimizer_state = optimizer.update(grads, state.optimizer_state)
        policy_params = optax.apply_updates(state.policy_params, updates)
        normalizer = state.normalizer_params
        if config.normalize_observations:
            normalizer = running_statistics.update(normalizer, observations, pmap_axis_name=DEVICE_AXIS)
        metrics = {
            "loss": jax.lax.pmean(loss, DEVICE_AXIS),
            "grad_norm": optax.global_norm(grads),
            "params_norm": optax.global_norm(policy_params),
        }
        new = state.replace(
            optimizer_state=optimizer_state,
            policy_params=jax.lax.stop_gradient(policy_params),
            normalizer_params=normalizer,
            env_state=jax.lax.stop_gradient(env_state),
            key=key,
        )
        return new, metrics

    def params(state: TrainState) -> AgentParams:
        return AgentParams(state.normalizer_params, state.policy_params)

    evaluate = driver.policy_evaluator(make_policy, params, eval_env, config)
    return Trainer(init=init, update=update, evaluate=evaluate, params=params)


make_train, train = driver.entry_points("apg", make_trainer)
