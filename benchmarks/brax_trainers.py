"""brax's own `ppo.train` / `sac.train` on this package's recipe, over seeds, scored on the paper's test.

`python -m benchmarks.brax_trainers [--algos ppo,sac] [--seeds 5] [--quick] [--out FILE]` trains one seed a call
with `brax_recipe.training_kwargs(algo, seed=s)` (this package's settings, training env and networks), scores each
seed's deterministic policy on the paper's test (nonlinear deterministic) beside LQR, and writes mean, 95 % CI,
worst seed, wall time and env steps per second as JSON. brax's own trainers need jax < 0.10.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from typing import Any

import jax
import numpy as np

from benchmarks.machine_info import machine
from benchmarks.trainer_scores import VARIANT, lqr_reward, summary, summary_line
from quadsim_jax.agents import brax_recipe
from quadsim_jax.evaluation import paper

ALGOS = ("ppo", "sac")
QUICK = {"ppo": {"num_timesteps": 20_480, "num_evals": 2}, "sac": {"num_timesteps": 8_192, "num_evals": 2}}


def brax_own_trainers_run() -> bool:
    """Whether brax 0.14's `train` functions can run on this jax (they call `jax.device_put_replicated`)."""
    return hasattr(jax, "device_put_replicated")


def _train(algo: str):
    """brax's `train` function of `algo` (the function `train` of the module `train`)."""
    if algo == "ppo":
        from brax.training.agents.ppo import train as module
    else:
        from brax.training.agents.sac import train as module
    return module.train


def seed_reward(algo: str, seed: int, quick: bool) -> tuple[float, float, int]:
    """Paper-test reward, training wall seconds (compile included) and env steps of one seed of brax's `algo`."""
    kwargs = brax_recipe.training_kwargs(algo, seed=seed, **(QUICK[algo] if quick else {}))
    start = time.perf_counter()
    make_policy, params, _ = _train(algo)(**kwargs)
    jax.block_until_ready(params)
    seconds = time.perf_counter() - start
    result = paper.evaluate(brax_recipe.policy(make_policy, params), variants=(VARIANT,), timing_repeats=1)
    return float(result[VARIANT].metrics["total_reward"]), seconds, int(kwargs["num_timesteps"])


def run(algos=ALGOS, seeds: int = 5, quick: bool = False, log=print) -> dict[str, Any]:
    """Each of `algos` over seeds 0..seeds-1, with LQR's paper-test reward beside."""
    lqr = lqr_reward()
    results: dict[str, Any] = {"machine": machine(), "seeds": seeds, "quick": quick, "lqr": lqr, "trainers": {}}
    for algo in algos:
        runs = [seed_reward(algo, seed, quick) for seed in range(seeds)]
        rewards = np.array([reward for reward, _, _ in runs])
        record = summary(rewards, runs[0][2], float(sum(s for _, s, _ in runs)))
        results["trainers"][f"brax_{algo}"] = record
        log(summary_line(f"brax_{algo}", record, lqr))
    return results


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.brax_trainers", description=__doc__)
    parser.add_argument("--algos", default=",".join(ALGOS), help=f"comma-separated, of {', '.join(ALGOS)}")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per trainer, one a call (default 5)")
    parser.add_argument("--quick", action="store_true", help="a few thousand steps each: checks that all run")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("brax_trainers.json"))
    args = parser.parse_args(argv)
    if args.seeds < 2:
        parser.error(f"--seeds must be at least 2 for a confidence interval; got {args.seeds}")
    algos = tuple(args.algos.split(","))
    unknown = sorted(set(algos) - set(ALGOS))
    if unknown:
        parser.error(f"--algos must be among {', '.join(ALGOS)}; got {', '.join(unknown)}")
    if not brax_own_trainers_run():
        parser.exit(1, f"brax's own trainers need jax < 0.10 (this is jax {jax.__version__}): pip install jax==0.9.2\n")
    args.out.write_text(json.dumps(run(algos, args.seeds, args.quick), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
