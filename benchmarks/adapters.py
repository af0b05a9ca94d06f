"""Steps per second of the Gymnasium env, the Gymnasium vector env and the SB3 VecEnv under random actions."""

from __future__ import annotations

import time
from typing import Any

import jax
import numpy as np

from quadsim_jax.adapters.gymnasium import QuadSimGymEnv, QuadSimVectorEnv
from quadsim_jax.config import EnvConfig

WARMUP_CALLS = EnvConfig().episode_steps + 2  # compiles the step and the reset after an episode ends


def _rate(step, actions, seconds: float) -> tuple[float, float, int]:
    """Calls per wall second and per CPU second of this process (robust to a shared CPU), and calls."""
    for i in range(WARMUP_CALLS):
        step(actions[i % len(actions)])
    calls, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while True:
        step(actions[calls % len(actions)])
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls / elapsed, calls / (time.process_time() - cpu_start), calls


def _single(settings: dict[str, Any], seconds: float, rng: np.random.Generator) -> dict[str, float]:
    env = QuadSimGymEnv(**settings)
    env.reset(seed=0)

    def step(action):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    actions = rng.uniform(-1, 1, (1000, 3)).astype(np.float32)
    steps_per_s, per_cpu_s, calls = _rate(step, actions, seconds)
    return {"steps_per_s": steps_per_s, "steps_per_cpu_s": per_cpu_s, "steps": calls}


def _vector(settings, num_envs: int, seconds: float, rng) -> dict[str, float]:
    env = QuadSimVectorEnv(num_envs, **settings)
    env.reset(seed=0)
    return _batched_rate(env.step, num_envs, seconds, rng)


def _sb3(settings, num_envs: int, seconds: float, rng) -> dict[str, float]:
    from quadsim_jax.adapters.sb3 import QuadSimVecEnv

    env = QuadSimVecEnv(num_envs, **settings)
    env.seed(0)
    env.reset()
    return _batched_rate(env.step, num_envs, seconds, rng)


def _batched_rate(step, num_envs: int, seconds: float, rng) -> dict[str, float]:
    actions = rng.uniform(-1, 1, (16, num_envs, 3)).astype(np.float32)
    calls_per_s, per_cpu_s, calls = _rate(step, actions, seconds)
    return {
        "env_steps_per_s": calls_per_s * num_envs,
        "env_steps_per_cpu_s": per_cpu_s * num_envs,
        "calls": calls,
        "num_envs": num_envs,
    }


SMALL_VECTOR = 8  # the "small vector env" that must at least match one single env


def _render_episode() -> dict[str, float]:
    """Wall seconds to render one 250-step episode frame by frame (what a video recorder does)."""
    from gymnasium.wrappers import RenderCollection

    env = RenderCollection(QuadSimGymEnv(render_mode="rgb_array"))
    env.reset(seed=0)
    start = time.perf_counter()
    done, frames = False, 0
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        done = terminated or truncated
    frames = len(env.render())
    seconds = time.perf_counter() - start
    return {"frames": frames, "seconds": seconds, "ms_per_frame": 1e3 * seconds / frames}


def benchmark_adapters(
    num_envs: int = 1024,
    seconds: float = 2.0,
    nonlinear: bool = True,
    stochastic: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """Times each adapter under uniform random actions for about `seconds` each (after a warm-up).

    Returns {"setup", "single", "vector_small", "vector", "render", "sb3"} dicts; "sb3" is absent without
    stable_baselines3.
    """
    settings = {"nonlinear": nonlinear, "stochastic": stochastic}
    rng = np.random.default_rng(seed)
    results: dict[str, Any] = {
        "setup": {
            **settings,
            "num_envs": num_envs,
            "seconds": seconds,
            "backend": jax.default_backend(),
            "cpu_async_dispatch": bool(jax.config.values["jax_cpu_enable_async_dispatch"]),
        },
        "single": _single(settings, seconds, rng),
        "vector_small": _vector(settings, SMALL_VECTOR, seconds, rng),
        "vector": _vector(settings, num_envs, seconds, rng),
        "render": _render_episode(),
    }
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return results
    results["sb3"] = _sb3(settings, num_envs, seconds, rng)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(benchmark_adapters(), indent=2))
