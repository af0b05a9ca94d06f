"""What in the env's interface keeps rejax's PPO at its defaults from learning: the reward's scale or the
observation's (`python -m benchmarks.rejax_interface [--steps 1000000] [--seeds 5] [--out FILE]`; the `rejax`
extra).

Each variant trains rejax's PPO at its defaults (64 envs) on `benchmarks.gymnax_trainers.TRAINING`, with the
reward multiplied by 1 or 100 and the observation as it is or divided by the limits (angles by pi, rates by 35
rad/s), every seed at once; it records rejax's own evaluation return (its stochastic policy, in the env's reward
units) at each of its evaluations and each seed's deterministic policy on the paper's test.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import gymnax_trainers
from benchmarks.machine_info import machine
from quadsim_jax.adapters import gymnax as gymnax_adapter
from quadsim_jax.rollout import stateless

LIMITS = np.array([np.pi, 35.0, np.pi, 35.0, np.pi, 35.0], np.float32)  # the errors' scales: rad, rad/s
VARIANTS = ((1.0, False), (100.0, False), (1.0, True), (100.0, True))  # (reward scale, observation / limits)


class ScaledEnv(gymnax_adapter.LegacyGymnaxQuadSimEnv):
    """The gymnax env with its reward multiplied by `reward_scale` and its observation by `obs_scale`."""

    def __init__(self, core, reward_scale: float, obs_scale: np.ndarray):
        super().__init__(core)
        self.reward_scale, self.obs_scale = reward_scale, jnp.asarray(obs_scale, jnp.float32)

    @partial(jax.jit, static_argnames=("self",))
    def step(self, key, state, action, params=None):
        """The env's step, scaled."""
        obs, state, reward, done, info = super().step(key, state, action, params)
        return obs * self.obs_scale, state, reward * self.reward_scale, done, info

    @partial(jax.jit, static_argnames=("self",))
    def reset(self, key, params=None):
        """The env's reset, its observation scaled."""
        obs, state = super().reset(key, params)
        return obs * self.obs_scale, state


def measure(reward_scale: float, by_limits: bool, steps: int, seeds: int) -> dict[str, Any]:
    """One variant: rejax's evaluation returns over training and the paper-test reward per seed."""
    import rejax

    base, params = gymnax_adapter.make_legacy(**gymnax_trainers.TRAINING)
    obs_scale = 1.0 / LIMITS if by_limits else np.ones(6, np.float32)
    env = ScaledEnv(base.core, reward_scale, obs_scale)
    algo = rejax.get_algo("ppo").create(
        env=env, env_params=params, total_timesteps=steps, eval_freq=steps // 4, num_envs=64
    )
    start = time.perf_counter()
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    states, (_, returns) = jax.block_until_ready(jax.jit(jax.vmap(algo.train))(keys))
    seconds = time.perf_counter() - start

    def policy_of(state):
        def act(obs):
            mean = algo.actor.apply(
                state.actor_ts.params, (obs * obs_scale)[None], method=lambda m, o: m._action_dist(o).mean()
            )
            return jnp.clip(mean[0], -1.0, 1.0)

        return stateless(act)

    paper = gymnax_trainers._paper_rewards(policy_of, states)
    return {
        "reward_scale": reward_scale,
        "observation_by_limits": by_limits,
        "env_steps": steps,
        "train_s": seconds,
        "rejax_eval_return": (np.asarray(returns).mean(axis=(0, 2)) / reward_scale).tolist(),
        "paper_test": paper.tolist(),
        "paper_test_mean": float(paper.mean()),
        "paper_test_worst": float(paper.min()),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rejax_interface", description=__doc__)
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps per seed")
    parser.add_argument("--seeds", type=int, default=5, help="seeds, trained at once")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("rejax_interface.json"))
    args = parser.parse_args(argv)
    rows = []
    for reward_scale, by_limits in VARIANTS:
        rows.append(measure(reward_scale, by_limits, args.steps, args.seeds))
        row = rows[-1]
        print(
            f"reward x{reward_scale:g}, observation {'/ limits' if by_limits else 'as is'}: paper's test "
            f"{row['paper_test_mean']:.3f} (worst {row['paper_test_worst']:.3f}); rejax's evaluation "
            f"{row['rejax_eval_return'][0]:.1f} -> {row['rejax_eval_return'][-1]:.1f} ({row['train_s']:.0f} s)",
            flush=True,
        )
    args.out.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
