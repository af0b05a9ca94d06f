"""SB3's PPO through the Gymnasium adapter, with torch's default intra-op threads and with one, in one process.

    python -m benchmarks.sb3_threads [--timesteps 8192] [--envs 4] [--n-steps 2048] [--rounds 2] [--out DIR]

On a small CPU torch's threads contend with JAX's (the env's step) for the same cores; the rows say how much
`torch.set_num_threads(1)` buys. The settings alternate round by round, so both see the same machine.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from typing import Any

from benchmarks.machine_info import machine

ENV_ID = "quadsim_jax/NonlinearDeterministic-v0"


def train_rate(model, timesteps: int) -> float:
    """Env steps per second of `model.learn(timesteps)`, continuing its training."""
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - start)


def sweep(timesteps: int = 8192, envs: int = 4, rounds: int = 2, n_steps: int = 2048) -> dict[str, Any]:
    """PPO's training rate (SB3's defaults but `n_steps` per env and rollout) with torch's default threads and with
    one, `rounds` times each, alternating."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    import quadsim_jax  # noqa: F401  (registers the Gymnasium ids)

    default_threads = torch.get_num_threads()
    model = stable_baselines3.PPO("MlpPolicy", make_vec_env(ENV_ID, n_envs=envs, seed=0), n_steps=n_steps, seed=0)
    model.learn(total_timesteps=n_steps * envs)  # compiles the env's jitted step and warms torch
    rows: dict[int, list[float]] = {default_threads: [], 1: []}
    for _ in range(rounds):
        for threads in rows:
            torch.set_num_threads(threads)
            rows[threads].append(train_rate(model, timesteps))
    torch.set_num_threads(default_threads)
    best = {threads: max(rates) for threads, rates in rows.items()}
    return {
        "machine": machine(),
        "timesteps": timesteps,
        "envs": envs,
        "n_steps": n_steps,
        "default_threads": default_threads,
        "rates": {str(threads): rates for threads, rates in rows.items()},
        "speedup_one_thread": best[1] / best[default_threads],
    }


def main(argv: list[str] | None = None) -> int:
    """Runs the sweep, prints it and writes `sb3_threads.json` into `--out`."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sb3_threads", description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=8192, help="env steps timed per round and setting")
    parser.add_argument("--n-steps", type=int, default=2048, help="PPO's rollout length per env (SB3's default)")
    parser.add_argument("--envs", type=int, default=4, help="envs of SB3's make_vec_env")
    parser.add_argument("--rounds", type=int, default=2, help="rounds, the settings alternating")
    parser.add_argument("--out", default=None, help="folder for sb3_threads.json")
    args = parser.parse_args(argv)
    result = sweep(args.timesteps, args.envs, args.rounds, args.n_steps)
    for threads, rates in result["rates"].items():
        print(f"torch threads {threads}: {', '.join(f'{r:,.0f}' for r in rates)} env steps/s")
    print(f"one thread / default ({result['default_threads']}): {result['speedup_one_thread']:.2f}x")
    if args.out:
        pathlib.Path(args.out).mkdir(parents=True, exist_ok=True)
        (pathlib.Path(args.out) / "sb3_threads.json").write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
