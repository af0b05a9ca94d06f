"""The recipe for brax's own `ppo.train` / `sac.train` (jax < 0.10, where they run) on this package's env.

`training_kwargs("ppo" | "sac")` holds this package's default settings, training env and structured networks;
`policy(make_policy, params)` turns what brax's trainers return into a `quadsim_jax.Policy` for the paper's test.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from quadsim_jax.adapters.brax import wrap_for_training
from quadsim_jax.agents import checkpoint, driver
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.rollout import Policy, from_inference

# The fields of this package's PPOConfig / SACConfig that brax's own `train` takes under the same name.
TRAIN_ARGUMENTS = {
    "ppo": (
        "num_timesteps",
        "num_envs",
        "learning_rate",
        "entropy_cost",
        "discounting",
        "unroll_length",
        "batch_size",
        "num_minibatches",
        "num_updates_per_batch",
        "normalize_observations",
        "reward_scaling",
        "clipping_epsilon",
        "gae_lambda",
        "max_grad_norm",
        "num_evals",
        "num_eval_envs",
        "deterministic_eval",
    ),
    "sac": (
        "num_timesteps",
        "num_envs",
        "learning_rate",
        "discounting",
        "batch_size",
        "normalize_observations",
        "reward_scaling",
        "tau",
        "min_replay_size",
        "max_replay_size",
        "grad_updates_per_step",
        "num_evals",
        "num_eval_envs",
        "deterministic_eval",
    ),
}


def training_kwargs(algo: str, **overrides: Any) -> dict[str, Any]:
    """Keyword arguments for brax's own `ppo.train` (algo "ppo") or `sac.train` ("sac") at this package's defaults.

    The environment is `python -m train <algo>`'s training env, `wrap_env_fn` is `wrap_for_training` (auto-reset
    into new episodes), the evaluation env is the validation battery's (random references and attitudes), and
    `network_factory` builds the odd, per-axis policy (and SAC's per-axis critic) of `quadsim_jax.agents.networks`,
    PPO's with its initial output scale and std floor (brax's trainer cannot freeze its normaliser).
    The settings are `PPOConfig` / `SACConfig`'s defaults under brax's names (brax's SAC fixes its temperature's
    rate and target entropy itself, to the same values); `overrides` replace any keyword (`seed`, `num_timesteps`).
    """
    if algo not in TRAIN_ARGUMENTS:
        raise ValueError(f"algo must be one of {', '.join(TRAIN_ARGUMENTS)} (brax's own trainers); got {algo!r}")
    config = RunConfig.default(algo)
    env, eval_env = driver.training_envs(config)
    kwargs = {name: getattr(config.trainer, name) for name in TRAIN_ARGUMENTS[algo]}
    kwargs.update(
        environment=env,
        eval_env=eval_env,
        episode_length=env.episode_length,
        wrap_env_fn=wrap_for_training,
        network_factory=checkpoint.config_network_factory(config),
        seed=0,
    )
    return {**kwargs, **overrides}


def policy(make_policy: Callable[..., Any], params: Any, deterministic: bool = True) -> Policy:
    """The `quadsim_jax.Policy` of brax's `make_policy(params)`, as `ppo.train` and `sac.train` return them (the
    mean action by default; a stochastic one draws its noise from the key given to `Policy.init`)."""
    return from_inference(make_policy(params, deterministic=deterministic), deterministic)
