"""`python -m train compare`: classical controllers and trained checkpoints on the paper's test (Table 3, Figure 2).

Writes `<out>/comparison.md`, `<out>/comparison.csv` and `<out>/figure2.png` (one episode per variant, the
paper's test); with `--robust N` also `<out>/robust.md` and `<out>/robust.csv` (N episodes per variant with
random references, initial attitudes and noise seeds; mean and 95 % confidence interval).
"""

from __future__ import annotations

import argparse
import os
import sys

FAST_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
# XLA:CPU's fusion emitters run the nonlinear env's scan body ~10^4 times slower (jax 0.9.2); the backend reads
# XLA_FLAGS when it first starts, which is after this import.
if FAST_CPU_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_CPU_FLAG).strip()

import jax  # noqa: E402

from quadsim_jax import evaluation  # noqa: E402
from quadsim_jax.controllers import CONTROLLERS  # noqa: E402
from quadsim_jax.metrics import METRICS  # noqa: E402


def build_parser(command: str = "compare") -> argparse.ArgumentParser:
    """The command's options."""
    parser = argparse.ArgumentParser(prog=f"python -m train {command}", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/compare", help="output folder (created if missing)")
    parser.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help=f"comma-separated controllers among {','.join(CONTROLLERS)}, or 'none'",
    )
    parser.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="[NAME=]PATH",
        help="a trained agent loaded with quadsim_jax.checkpoint.load_policy (repeatable)",
    )
    parser.add_argument(
        "--variants", default=",".join(evaluation.VARIANTS), help="comma-separated variants of the paper's test"
    )
    parser.add_argument("--robust", type=int, default=0, metavar="N", help="also run N random episodes per variant")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed for noise, references and attitudes")
    parser.add_argument("--t-end", type=float, default=None, help="episode end in s (default: the paper's 5 s)")
    parser.add_argument("--timing-repeats", type=int, default=3, help="timed calls per episode (median)")
    return parser


def _split(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip() and item.strip() != "none"]


def load_checkpoints(specs: list[str]) -> dict:
    """`{name: Policy}` for each `[NAME=]PATH`; checkpoints that cannot be loaded are skipped with a message."""
    if not specs:
        return {}
    try:
        from quadsim_jax.checkpoint import load_policy
    except ImportError as error:
        print(f"skipping checkpoints {specs}: quadsim_jax.checkpoint.load_policy is unavailable ({error})")
        return {}
    policies = {}
    for spec in specs:
        name, _, path = spec.rpartition("=")
        name = name or os.path.basename(os.path.normpath(path))
        if not os.path.exists(path):
            print(f"skipping checkpoint {name!r}: {path} does not exist")
            continue
        policies[name] = load_policy(path)
    return policies


def main(command: str = "compare", argv: list[str] | None = None) -> int:
    """Runs the comparison and writes its tables and figure; returns the exit status."""
    args = build_parser(command).parse_args(argv)
    controllers = _split(args.controllers)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ValueError(f"--controllers must be among {list(CONTROLLERS)}; got {unknown}")
    variants = tuple(_split(args.variants))
    unknown = [v for v in variants if v not in evaluation.VARIANTS]
    if unknown:
        raise ValueError(f"--variants must be among {list(evaluation.VARIANTS)}; got {unknown}")
    if args.robust < 0 or args.robust == 1:
        raise ValueError(f"--robust must be 0 (off) or at least 2 episodes; got {args.robust}")
    env_kwargs = {} if args.t_end is None else {"t_end": args.t_end}

    policies = {name: CONTROLLERS[name] for name in controllers}
    policies.update(load_checkpoints(args.checkpoint))
    if not policies:
        print("nothing to compare: no controllers selected and no checkpoint loaded", file=sys.stderr)
        return 2

    key = jax.random.PRNGKey(args.seed)
    results = {}
    for name, policy in policies.items():
        results[name] = evaluation.evaluate(
            policy, key, variants, timing_repeats=args.timing_repeats, env_kwargs=env_kwargs
        )
        _report(name, results[name])
    paths = list(evaluation.write_tables(results, args.out, "comparison"))
    trajectories = {name: {v: r.trajectory for v, r in per.items()} for name, per in results.items()}
    paths.append(evaluation.plot_responses(trajectories, os.path.join(args.out, "figure2.png")))

    if args.robust:
        robust = {
            name: evaluation.evaluate_robust(policy, key, args.robust, variants, env_kwargs=env_kwargs)
            for name, policy in policies.items()
        }
        paths += evaluation.write_tables(robust, args.out, "robust")
    print("wrote " + ", ".join(paths))
    return 0


def _report(name: str, per_variant: dict) -> None:
    for variant, result in per_variant.items():
        cells = ", ".join(f"{m}={result.summary[m][0]:.4g}" for m in METRICS)
        print(f"{name:>15} | {variant:<24} | {cells}", flush=True)
