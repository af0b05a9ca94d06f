"""A purejaxrl-style PPO on the gymnax adapter's five-value step: `make_train(config)` returns one jitted `train(key)`.

Written here as a client of the gymnax protocol (not this package's trainers): a Gaussian MLP actor-critic,
a running observation normaliser, GAE that bootstraps at the time limit from `info["final_observation"]`,
and epochs of minibatch updates on the clipped surrogate. `jax.vmap(train)(keys)` trains many seeds at once.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from quadsim_jax.adapters import gymnax as gymnax_adapter
from quadsim_jax.rollout import Policy, stateless


@dataclasses.dataclass(frozen=True)
class Config:
    """PPO settings; one update uses `num_envs * num_steps` env steps."""

    total_timesteps: int = 2_000_000
    num_envs: int = 256
    num_steps: int = 32
    update_epochs: int = 4
    num_minibatches: int = 8
    learning_rate: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    reward_scale: float = 10.0
    hidden: int = 64

    @property
    def num_updates(self) -> int:
        """Updates in the run."""
        return self.total_timesteps // (self.num_envs * self.num_steps)


class ActorCritic(nn.Module):
    """tanh MLPs: the action mean with a state-independent log std, and the value."""

    action_dim: int
    hidden: int

    @nn.compact
    def __call__(self, obs):
        def mlp(x, out, scale):
            for _ in range(2):
                x = nn.tanh(nn.Dense(self.hidden, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(x))
            return nn.Dense(out, kernel_init=nn.initializers.orthogonal(scale))(x)

        mean = mlp(obs, self.action_dim, 0.01)
        log_std = self.param("log_std", nn.initializers.constant(-0.5), (self.action_dim,))
        return mean, log_std, mlp(obs, 1, 1.0)[..., 0]


class Normalizer(NamedTuple):
    """Running mean and variance of the observations (Chan's parallel update)."""

    mean: jax.Array  # (obs,)
    var: jax.Array  # (obs,)
    count: jax.Array  # ()

    def update(self, batch: jax.Array) -> Normalizer:
        """The statistics with `batch` (n, obs) added."""
        n = batch.shape[0]
        delta = batch.mean(0) - self.mean
        total = self.count + n
        m2 = self.var * self.count + batch.var(0) * n + delta**2 * self.count * n / total
        return Normalizer(self.mean + delta * n / total, m2 / total, total)

    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.clip((obs - self.mean) / jnp.sqrt(self.var + 1e-8), -10.0, 10.0)


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array  # plus gamma V(final obs) where the time limit ended the episode
    done: jax.Array


def _log_prob(mean, log_std, action):
    return jnp.sum(-0.5 * ((action - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * np.log(2 * np.pi), -1)


def make_train(config: Config = Config(), **settings: Any):
    """`train(key) -> (params, normalizer, episode returns (num_updates,))` on `make_legacy(**settings)`."""
    env, env_params = gymnax_adapter.make_legacy(**settings)
    network = ActorCritic(env.num_actions, config.hidden)
    batch = config.num_envs * config.num_steps
    minibatch = batch // config.num_minibatches
    vmap_reset = jax.vmap(env.reset, in_axes=(0, None))
    vmap_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def train(key):
        key, k_init, k_reset = jax.random.split(key, 3)
        obs, env_state = vmap_reset(jax.random.split(k_reset, config.num_envs), env_params)
        size = obs.shape[-1]
        params = network.init(k_init, jnp.zeros(size))
        optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.learning_rate))
        opt_state = optimizer.init(params)
        norm = Normalizer(jnp.zeros(size), jnp.ones(size), jnp.asarray(1e-4)).update(obs)
        returns = jnp.zeros(config.num_envs)

        def env_step(carry, _):
            params, norm, env_state, obs, returns, last, key = carry
            key, k_act, k_env = jax.random.split(key, 3)
            mean, log_std, value = network.apply(params, norm(obs))
            action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape)
            keys = jax.random.split(k_env, config.num_envs)
            next_obs, env_state, reward, done, info = vmap_step(keys, env_state, jnp.clip(action, -1, 1), env_params)
            final_value = network.apply(params, norm(info["final_observation"]))[2]
            bootstrap = jnp.where(info["truncated"], config.gamma * final_value, 0.0)
            scaled = config.reward_scale * reward + bootstrap
            transition = Transition(norm(obs), action, _log_prob(mean, log_std, action), value, scaled, done)
            returns = returns + reward
            last = jnp.where(done, returns, last)
            returns = jnp.where(done, 0.0, returns)
            return (params, norm, env_state, next_obs, returns, last, key), transition

        def advantages(traj, last_value):
            def backward(carry, t):
                gae, next_value = carry
                delta = t.reward + config.gamma * next_value * (1 - t.done) - t.value
                gae = delta + config.gamma * config.gae_lambda * (1 - t.done) * gae
                return (gae, t.value), gae

            _, adv = jax.lax.scan(backward, (jnp.zeros_like(last_value), last_value), traj, reverse=True)
            return adv, adv + traj.value

        def loss(params, t, adv, target):
            mean, log_std, value = network.apply(params, t.obs)
            ratio = jnp.exp(_log_prob(mean, log_std, t.action) - t.log_prob)
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            actor = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv).mean()
            entropy = jnp.sum(log_std + 0.5 * np.log(2 * np.pi * np.e))
            return actor + config.vf_coef * jnp.mean((value - target) ** 2) - config.ent_coef * entropy

        def update(carry, _):
            params, opt_state, norm, env_state, obs, returns, last, key = carry
            (params, _, env_state, obs, returns, last, key), traj = jax.lax.scan(
                env_step, (params, norm, env_state, obs, returns, last, key), None, config.num_steps
            )
            adv, target = advantages(traj, network.apply(params, norm(obs))[2])
            norm = norm.update(obs)

            def epoch(carry, _):
                params, opt_state, key = carry
                key, k_perm = jax.random.split(key)
                order = jax.random.permutation(k_perm, batch)
                data = jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:])[order], (traj, adv, target))
                data = jax.tree.map(lambda x: x.reshape((config.num_minibatches, minibatch) + x.shape[1:]), data)

                def sgd(carry, mb):
                    params, opt_state = carry
                    grads = jax.grad(loss)(params, *mb)
                    updates, opt_state = optimizer.update(grads, opt_state)
                    return (optax.apply_updates(params, updates), opt_state), None

                (params, opt_state), _ = jax.lax.scan(sgd, (params, opt_state), data)
                return (params, opt_state, key), None

            (params, opt_state, key), _ = jax.lax.scan(epoch, (params, opt_state, key), None, config.update_epochs)
            return (params, opt_state, norm, env_state, obs, returns, last, key), last.mean()

        start = (params, opt_state, norm, env_state, obs, returns, jnp.zeros(config.num_envs), key)
        (params, _, norm, *_), episode_returns = jax.lax.scan(update, start, None, config.num_updates)
        return params, norm, episode_returns

    return jax.jit(train), network


def policy(network: ActorCritic, params: Any, norm: Normalizer) -> Policy:
    """The trained actor's mean action as a deterministic `Policy`."""
    return stateless(lambda obs: jnp.clip(network.apply(params, norm(obs))[0], -1.0, 1.0))
