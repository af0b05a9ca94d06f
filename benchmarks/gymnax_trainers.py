"""gymnax-protocol trainers on the gymnax adapter, over seeds: rejax's PPO and SAC, and a purejaxrl-style PPO.

`python -m benchmarks.gymnax_trainers [--seeds 5] [--quick] [--out FILE]` trains each client with its own
defaults (rejax's, and `purejaxrl_ppo.Config`) on `make_legacy(**TRAINING)` or, for the `_ready` clients,
`make_legacy(**READY)`, every seed at once (`jax.vmap` of one jitted `train`), then scores each seed's deterministic
policy on the paper's test (nonlinear deterministic, observed as it trained) beside LQR, and writes mean, 95 % CI,
worst seed, wall time and env steps per second as JSON.

`TRAINING` is the training env of this package's PPO and SAC: random initial attitudes and no soft-limit
termination (every reward is negative and termination carries no penalty, so a terminating env teaches an agent to
spin up and end its episodes early). `READY` adds observations over their limits: the training-ready Gymnasium ids.
`rejax_ppo_recipe` trains `quadsim_jax.adapters.gymnax.rejax_config("ppo", seed)` for seeds 0..seeds-1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import purejaxrl_ppo
from benchmarks.machine_info import machine
from benchmarks.trainer_scores import VARIANT, lqr_reward, summary, summary_line
from quadsim_jax import variants
from quadsim_jax.adapters import gymnax as gymnax_adapter
from quadsim_jax.agents.configs import TRAIN_ENVS
from quadsim_jax.evaluation import paper

TRAINING = dataclasses.asdict(TRAIN_ENVS["ppo"])
READY = variants.training_ready(VARIANT)  # the training-ready ids' settings: observations over their limits


def _paper_rewards(policy_of, params, settings: dict[str, Any] | None = None) -> np.ndarray:
    """Each member's reward on the paper's test, observed as it trained (the `observation_scale` of `settings`)."""
    env_kwargs = {"observation_scale": (settings or {}).get("observation_scale", "none")}
    results = paper.evaluate_population(policy_of, params, variants=(VARIANT,), timing_repeats=1, env_kwargs=env_kwargs)
    return np.asarray(results[VARIANT].metrics["total_reward"])


def train_rejax(
    name: str, settings: dict[str, Any], steps: int, seeds: int, env_settings: dict[str, Any] = TRAINING
) -> tuple[np.ndarray, float]:
    """Paper-test reward per seed and training wall seconds (compile included) of rejax's PPO or SAC."""
    import rejax

    env, params = gymnax_adapter.make_legacy(**env_settings)
    algo = rejax.get_algo(name).create(
        env=env,
        env_params=params,
        total_timesteps=steps,
        eval_freq=steps,
        skip_initial_evaluation=True,
        **settings,
    )
    start = time.perf_counter()
    states, _ = jax.block_until_ready(jax.jit(jax.vmap(algo.train))(jax.random.split(jax.random.PRNGKey(0), seeds)))
    seconds = time.perf_counter() - start

    return _paper_rewards(lambda state: gymnax_adapter.rejax_policy(algo, state), states, env_settings), seconds


def train_rejax_recipe(name: str, steps: int, seeds: int) -> tuple[np.ndarray, float]:
    """Paper-test reward per seed and training wall seconds of `gymnax_adapter.rejax_config(name, seed)`, seeds
    0..seeds-1 (rejax's PRNGKey(seed) each), `steps` env steps each."""
    import rejax

    recipes = [gymnax_adapter.rejax_config(name, seed=seed) for seed in range(seeds)]
    env, params, kwargs, _ = recipes[0]
    algo = rejax.get_algo(name).create(env=env, env_params=params, **{**kwargs, "total_timesteps": steps})
    start = time.perf_counter()
    states, _ = jax.block_until_ready(jax.jit(jax.vmap(algo.train))(jnp.stack([r.key for r in recipes])))
    seconds = time.perf_counter() - start
    return _paper_rewards(lambda state: gymnax_adapter.rejax_policy(algo, state), states, READY), seconds


def train_purejaxrl(steps: int, seeds: int) -> tuple[np.ndarray, float]:
    """Paper-test reward per seed and training wall seconds of `purejaxrl_ppo` at its defaults."""
    config = purejaxrl_ppo.Config(total_timesteps=steps)
    train, network = purejaxrl_ppo.make_train(config, **TRAINING)
    start = time.perf_counter()
    params, norm, _ = jax.block_until_ready(jax.vmap(train)(jax.random.split(jax.random.PRNGKey(0), seeds)))
    seconds = time.perf_counter() - start
    return _paper_rewards(lambda p: purejaxrl_ppo.policy(network, *p), (params, norm)), seconds


# client -> (env steps per seed, quick env steps, its trainer of (env steps, seeds)): rejax at its defaults beside the
# settings given, on the env given; rejax's PPO as `rejax_config` gives it; the purejaxrl-style PPO at its defaults
CLIENTS: dict[str, tuple[int, int, Callable[[int, int], tuple[np.ndarray, float]]]] = {
    "rejax_ppo": (2_000_000, 16_384, partial(train_rejax, "ppo", {"num_envs": 64}, env_settings=TRAINING)),
    "rejax_ppo_normalized": (
        2_000_000,
        16_384,
        partial(train_rejax, "ppo", {"num_envs": 64, "normalize_observations": True}, env_settings=TRAINING),
    ),
    "rejax_sac": (200_000, 4_096, partial(train_rejax, "sac", {"num_envs": 16}, env_settings=TRAINING)),
    "purejaxrl_ppo": (2_000_000, 16_384, train_purejaxrl),
    "rejax_ppo_ready": (2_000_000, 16_384, partial(train_rejax, "ppo", {"num_envs": 64}, env_settings=READY)),
    "rejax_sac_ready": (200_000, 4_096, partial(train_rejax, "sac", {"num_envs": 16}, env_settings=READY)),
    "rejax_ppo_recipe": (1_000_000, 16_384, partial(train_rejax_recipe, "ppo")),
}


def run(seeds: int = 5, quick: bool = False, clients=tuple(CLIENTS), log=print) -> dict[str, Any]:
    """The named clients' paper-test rewards over `seeds` seeds, with LQR's beside."""
    lqr = lqr_reward()
    results: dict[str, Any] = {"machine": machine(), "seeds": seeds, "quick": quick, "lqr": lqr, "trainers": {}}
    for name in clients:
        full, short, trainer = CLIENTS[name]
        total = short if quick else full
        rewards, seconds = trainer(total, seeds)
        results["trainers"][name] = summary(rewards, total, seconds)
        log(summary_line(name, results["trainers"][name], lqr))
    return results


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.gymnax_trainers", description=__doc__)
    parser.add_argument("--seeds", type=int, default=5, help="seeds per trainer, trained at once (default 5)")
    parser.add_argument("--quick", action="store_true", help="a few thousand steps each: checks that all run")
    parser.add_argument("--clients", default=",".join(CLIENTS), help=f"comma-separated, of {', '.join(CLIENTS)}")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("gymnax_trainers.json"))
    args = parser.parse_args(argv)
    if args.seeds < 2:
        parser.error(f"--seeds must be at least 2 for a confidence interval; got {args.seeds}")
    clients = tuple(args.clients.split(","))
    unknown = sorted(set(clients) - set(CLIENTS))
    if unknown:
        parser.error(f"--clients must be among {', '.join(CLIENTS)}; got {', '.join(unknown)}")
    args.out.write_text(json.dumps(run(args.seeds, args.quick, clients), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
