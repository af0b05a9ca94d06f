"""PPO for one or many seeds in one program, after brax's `ppo.train` and purejaxrl's `make_train`.

brax's PPO update (its networks, loss, observation normaliser and rollout code) is written here as pure
functions: `make_trainer` returns them, `make_train` composes them into one jittable `train(key)` that can
be vmapped over seeds, and `train` drives them from Python with progress reports between evaluations. In
`train` the seeds are vmapped and each seed's envs are split over the local devices (`jax.pmap`, gradients
and normaliser statistics averaged over devices), so N seeds cost one compilation and every device works on
every seed. Each seed has its own networks, optimiser, normaliser, envs and key.

The update is brax's: rollouts of `unroll_length` steps from `num_envs` envs, the normaliser updated on the
batch, then `num_updates_per_batch` epochs of SGD over `num_minibatches` shuffled minibatches; with the
`ADAPTIVE_KL` schedule the learning rate follows the KL of each minibatch and the normaliser is updated
after SGD, as brax does.
"""

from __future__ import annotations

import functools
import math
import operator
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from quadsim_jax import _brax_compat  # noqa: F401  (imported before brax)
from quadsim_jax.adapters.brax import BraxQuadSimEnv, wrap_for_training
from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.ppo_config import PPOConfig
from quadsim_jax.rollout import rollout, stateless

# isort: split
from brax.training import acting
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer

DEVICE_AXIS = "devices"


@struct.dataclass
class TrainState:
    """One seed's learner and its share of the envs on one device."""

    optimizer_state: Any
    params: ppo_losses.PPONetworkParams
    normalizer_params: running_statistics.RunningStatisticsState
    env_state: Any  # brax State of (num_envs / devices,) envs
    key: jax.Array
    env_steps: jax.Array  # () int32 env steps of this seed, all devices together


class Trainer(NamedTuple):
    """Pure functions of one seed on one device; `update` and `init` call collectives over `DEVICE_AXIS`."""

    init: Callable[[jax.Array, jax.Array], TrainState]  # (seed key, device index) -> state
    update: Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]  # one training step
    evaluate: Callable[[TrainState, jax.Array], jax.Array]  # (state, key) -> (num_eval_envs,) total rewards
    restore: Callable[[TrainState, tuple], TrainState]  # (state, (normalizer, policy, value)) -> state


def make_trainer(
    env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv, config: PPOConfig, network_kwargs: dict, devices: int = 1
) -> Trainer:
    """The PPO update for `env` with envs split over `devices` devices; `eval_env` for evaluation."""
    config.validate(devices)
    wrapped = wrap_for_training(env, env.episode_length)
    normalize = running_statistics.normalize if config.normalize_observations else (lambda x, y: x)
    network = checkpoint.network_factory("ppo", **network_kwargs)(
        env.observation_size, env.action_size, preprocess_observations_fn=normalize
    )
    make_policy = ppo_networks.make_inference_fn(network)
    adaptive_kl = config.learning_rate_schedule == "ADAPTIVE_KL"
    adam = optax.inject_hyperparams(optax.adam) if adaptive_kl else optax.adam
    clip = [optax.clip_by_global_norm(config.max_grad_norm)] if config.max_grad_norm else []
    optimizer = optax.chain(*clip, adam(learning_rate=config.learning_rate))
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

    def update_normalizer(normalizer, observation):
        if not config.normalize_observations:
            return normalizer
        return running_statistics.update(normalizer, observation, pmap_axis_name=DEVICE_AXIS)

    def init(key: jax.Array, device: jax.Array) -> TrainState:
        k_policy, k_value, k_env, k_train = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(
            policy=network.policy_network.init(k_policy), value=network.value_network.init(k_value)
        )
        observation = specs.Array((env.observation_size,), jnp.dtype("float32"))
        return TrainState(
            optimizer_state=optimizer.init(params),
            params=params,
            normalizer_params=running_statistics.init_state(observation),
            env_state=wrapped.reset(jax.random.split(jax.random.fold_in(k_env, device), local_envs)),
            key=jax.random.fold_in(k_train, device),
            env_steps=jnp.zeros((), jnp.int32),
        )

    def restore(state: TrainState, params: tuple) -> TrainState:
        normalizer, policy, value = params
        restored = ppo_losses.PPONetworkParams(policy=policy, value=value)
        return state.replace(params=restored, normalizer_params=normalizer, optimizer_state=optimizer.init(restored))

    def minibatch_step(carry, data, normalizer):
        optimizer_state, params, key = carry
        key, k_loss = jax.random.split(key)
        (_, metrics), grads = grad_fn(params, normalizer, data, k_loss)
        grads = jax.lax.pmean(grads, DEVICE_AXIS)
        if adaptive_kl:
            kl_mean = jax.lax.pmean(metrics["kl_mean"], DEVICE_AXIS)
            optimizer_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
                optimizer_state,
                kl_mean,
                config.desired_kl,
                min_learning_rate=config.learning_rate_schedule_min_lr,
                max_learning_rate=config.learning_rate_schedule_max_lr,
            )
        else:
            lr = jnp.asarray(config.learning_rate, jnp.float32)
        updates, optimizer_state = optimizer.update(grads, optimizer_state, params)
        return (optimizer_state, optax.apply_updates(params, updates), key), {**metrics, "learning_rate": lr}

    def sgd_epoch(carry, _, data, normalizer):
        optimizer_state, params, key = carry
        key, k_perm, k_grad = jax.random.split(key, 3)
        shuffled = jax.tree.map(
            lambda x: jnp.reshape(jax.random.permutation(k_perm, x), (num_minibatches, -1) + x.shape[1:]), data
        )
        step = functools.partial(minibatch_step, normalizer=normalizer)
        (optimizer_state, params, _), metrics = jax.lax.scan(step, (optimizer_state, params, k_grad), shuffled)
        return (optimizer_state, params, key), metrics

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
            normalizer = update_normalizer(normalizer, data.observation)
        epoch = functools.partial(sgd_epoch, data=data, normalizer=normalizer)
        (optimizer_state, params, _), metrics = jax.lax.scan(
            epoch, (state.optimizer_state, state.params, k_sgd), None, length=config.num_updates_per_batch
        )
        if adaptive_kl:
            normalizer = update_normalizer(normalizer, data.observation)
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

    eval_core = eval_env.core

    def evaluate(state: TrainState, key: jax.Array) -> jax.Array:
        act = make_policy((state.normalizer_params, state.params.policy), deterministic=config.deterministic_eval)

        def episode(k):
            k_env, k_act = jax.random.split(k)
            policy = stateless(lambda obs: act(obs, k_act)[0])
            return rollout(eval_core, policy, k_env)[0].total_reward

        return jax.vmap(episode)(jax.random.split(key, config.num_eval_envs))

    return Trainer(init=init, update=update, evaluate=evaluate, restore=restore)


def make_train(env: BraxQuadSimEnv, eval_env: BraxQuadSimEnv, config: PPOConfig, network_kwargs: dict):
    """`train(key) -> (TrainState, metrics per training step)` on one device: jittable and vmappable."""
    trainer = make_trainer(env, eval_env, config, network_kwargs, devices=1)
    num_updates = config.num_epochs * config.updates_per_eval

    def train(key: jax.Array):
        def on_device(key):
            state = trainer.init(key, jnp.zeros((), jnp.int32))
            return jax.lax.scan(lambda s, _: trainer.update(s), state, None, length=num_updates)

        # a device axis of one, so the collectives of `update` have an axis to reduce over
        out = jax.vmap(on_device, axis_name=DEVICE_AXIS)(key[None])
        return jax.tree.map(lambda x: x[0], out)

    return train


class TrainResult(NamedTuple):
    """What `train` returns: per seed, the final and the best-evaluated `(normalizer, policy, value)` params."""

    params: list[tuple]
    best_params: list[tuple]  # the params of each seed's best mean evaluation reward
    best_steps: list[int]  # env steps at which each seed's best params were evaluated
    history: list[dict[str, Any]]  # one entry per evaluation: env_steps, wall_s, eval_rewards (seeds, episodes), ...


def local_devices(max_devices_per_host: int = 0) -> list[jax.Device]:
    """The local devices `train` uses: all, or the first `max_devices_per_host`."""
    devices = jax.local_devices()
    return devices[:max_devices_per_host] if max_devices_per_host else devices


def train(
    env: BraxQuadSimEnv,
    eval_env: BraxQuadSimEnv,
    config: PPOConfig,
    network_kwargs: dict,
    seeds: list[int],
    progress: Callable[[dict[str, Any]], None] | None = None,
    initial_params: tuple | None = None,
) -> TrainResult:
    """Trains every seed at once over the local devices; `progress(entry)` after each evaluation.

    `initial_params` `(normalizer, policy, value)` starts every seed from those networks (resume). Only this
    process's devices take part: in a `jax.distributed` run each process trains seeds of its own with no
    collective across processes (`python -m train` gathers them, `train.distributed`).
    """
    devices = local_devices(config.max_devices_per_host)
    trainer = make_trainer(env, eval_env, config, network_kwargs, len(devices))
    seed_keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    device_index = jnp.arange(len(devices), dtype=jnp.int32)

    def init(device):
        states = jax.vmap(trainer.init, in_axes=(0, None))(seed_keys, device)
        if initial_params is not None:
            states = jax.vmap(trainer.restore, in_axes=(0, None))(states, initial_params)
        return states

    states = jax.pmap(init, axis_name=DEVICE_AXIS, devices=devices)(device_index)

    def epoch(states):
        def one_seed(state):
            state, metrics = jax.lax.scan(lambda s, _: trainer.update(s), state, None, length=config.updates_per_eval)
            return state, jax.tree.map(jnp.mean, metrics)

        return jax.vmap(one_seed)(states)

    epoch = jax.pmap(epoch, axis_name=DEVICE_AXIS, devices=devices, donate_argnums=0)
    eval_key = jax.random.PRNGKey(0)

    @jax.jit
    def evaluate(states):
        first_device = jax.tree.map(lambda x: x[0], states)
        return jax.vmap(trainer.evaluate, in_axes=(0, None))(first_device, eval_key)

    start = time.perf_counter()
    history: list[dict[str, Any]] = []

    def report(steps: int, rewards: jax.Array, metrics: dict[str, Any], sps: float) -> None:
        entry = {
            "env_steps": steps,
            "wall_s": time.perf_counter() - start,
            "eval_rewards": jax.device_get(rewards).tolist(),
            "sps": sps,
            **{f"training/{k}": jax.device_get(v).mean(axis=0).tolist() for k, v in metrics.items()},
        }
        history.append(entry)
        if progress is not None:
            progress(entry)

    def learned(states) -> list[tuple]:
        first = jax.device_get(jax.tree.map(lambda x: x[0], states))
        every = (first.normalizer_params, first.params.policy, first.params.value)
        return [jax.tree.map(operator.itemgetter(i), every) for i in range(len(seeds))]

    best_reward = [-math.inf] * len(seeds)
    best_params: list[tuple | None] = [None] * len(seeds)
    best_steps = [0] * len(seeds)

    def keep_best(steps: int, rewards: jax.Array) -> None:
        means = jax.device_get(rewards).mean(axis=-1)
        improved = [i for i, m in enumerate(means) if m > best_reward[i]]
        if improved:
            current = learned(states)
            for i in improved:
                best_reward[i], best_params[i], best_steps[i] = float(means[i]), current[i], steps

    rewards = evaluate(states)
    report(0, rewards, {}, math.nan)
    keep_best(0, rewards)
    for epoch_index in range(config.num_epochs):
        tic = time.perf_counter()
        states, metrics = epoch(states)
        rewards = jax.block_until_ready(evaluate(states))
        steps = (epoch_index + 1) * config.updates_per_eval * config.steps_per_update
        sps = config.updates_per_eval * config.steps_per_update * len(seeds) / (time.perf_counter() - tic)
        report(steps, rewards, metrics, sps)
        keep_best(steps, rewards)
    return TrainResult(params=learned(states), best_params=best_params, best_steps=best_steps, history=history)
