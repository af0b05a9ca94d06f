"""`python -m train compare`: classical controllers and trained checkpoints on the paper's test (Table 3, Figure 2)."""

from __future__ import annotations

import argparse
import os
import pathlib
import re
import time
from collections.abc import Callable

import jax

from quadsim_jax import evaluation
from quadsim_jax import variants as variants_lib
from quadsim_jax.controllers import CONTROLLERS
from quadsim_jax.evaluation.metrics import METRICS
from train import flags
from train.cli import (
    HelpFormatter,
    Parser,
    UsageError,
    claim_run_folder,
    parse_variants,
    run_folder,
    run_main,
    split_list,
)


def build_parser(command: str = "compare") -> argparse.ArgumentParser:
    """The command's options."""
    parser = Parser(
        prog=f"python -m train {command}", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    parser.add_argument("--out", default=None, help="output folder (default: a new runs/compare-<timestamp>)")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace the comparison that --out holds (refused without it)"
    )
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
        help="a trained agent loaded with quadsim_jax.agents.checkpoint.load_policy (repeatable): a checkpoint, "
        "seed or run folder, named by its folder unless NAME= precedes it; a spec that is an existing path is a "
        "path (so a path holding '=' needs no name), any other splits at its first '='",
    )
    parser.add_argument(
        "--variants", default=",".join(variants_lib.NAMES), help="comma-separated variants of the paper's test"
    )
    parser.add_argument("--robust", type=int, default=0, metavar="N", help="also run N random episodes per variant")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed for noise, references and attitudes")
    parser.add_argument("--t-end", type=float, default=None, help="episode end in s (default: the paper's 5 s)")
    parser.add_argument("--timing-repeats", type=int, default=3, help="timed calls per episode (median)")
    return parser


def split_checkpoint_spec(spec: str) -> tuple[str, str]:
    """(name, path) of [NAME=]PATH: an existing path whole, else split at its first '='; the name, else its folder's."""
    name, equals, path = spec.partition("=")
    if os.path.exists(spec) or not equals:
        name, path = "", spec
    return name or os.path.basename(os.path.normpath(path)), path


def load_checkpoints(specs: list[str]) -> dict:
    """`{name: Policy}` per `[NAME=]PATH`; UsageError for a path holding no checkpoint or a name taken twice."""
    from quadsim_jax.agents.checkpoint import load_policy, resolve

    policies = {}
    for spec in specs:
        name, path = split_checkpoint_spec(spec)
        if not name:
            raise UsageError(f"--checkpoint {spec}: a path without a folder name of its own; name it as NAME=PATH")
        if name in policies or name in CONTROLLERS:
            raise UsageError(
                f"--checkpoint {spec}: the name {name!r} is taken (controllers and checkpoints need names of their "
                "own); give it one as NAME=PATH"
            )
        try:
            policies[name] = load_policy(resolve(path))
        except ValueError as error:
            raise UsageError(f"--checkpoint {spec}: {error}") from None
    return policies


def main(command: str = "compare", argv: list[str] | None = None) -> int:
    """Runs the comparison and writes its tables and figure; returns the exit status."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str] | None) -> int:
    args = build_parser(command).parse_args(argv)
    controllers = split_list(args.controllers)
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise UsageError(f"--controllers must be among {', '.join(CONTROLLERS)}; got {', '.join(unknown)}")
    variants = parse_variants(args.variants)
    if args.robust < 0 or args.robust == 1:
        raise UsageError(f"--robust must be 0 (off) or at least 2 episodes; got {args.robust}")
    flags.check_seed(args.seed, "--seed")
    flags.check_at_least(args.timing_repeats, "--timing-repeats", 1, "timed calls per episode")
    env_kwargs = {} if args.t_end is None else {"t_end": args.t_end}
    try:
        variants_lib.make_paper_eval(**env_kwargs)
    except (TypeError, ValueError) as error:
        raise UsageError(f"--t-end: {error}") from None
    policies = {name: CONTROLLERS[name] for name in controllers}
    policies.update(load_checkpoints(args.checkpoint))
    if not policies:
        raise UsageError("nothing to compare: no controllers selected and no checkpoint given")
    try:
        if args.robust:
            evaluation.check_memory(args.robust, len(policies), advice="lower --robust", variants=variants)
    except ValueError as error:
        raise UsageError(str(error)) from None
    out = str(run_folder(args.out, command))
    claim_run_folder(pathlib.Path(out), command, overwrite=args.overwrite)

    key = jax.random.PRNGKey(args.seed)
    results = {}
    start = time.perf_counter()

    def say(name: str, what: str) -> Callable[[str], None]:
        return lambda variant: print(f"    {name}: {what}, {variant} ({time.perf_counter() - start:.0f} s)", flush=True)

    for index, (name, policy) in enumerate(policies.items()):
        print(f"[{index + 1}/{len(policies)}] {name} on the paper's test ({len(variants)} variants)...", flush=True)
        results[name] = evaluation.evaluate(
            policy,
            key,
            variants,
            timing_repeats=args.timing_repeats,
            env_kwargs=env_kwargs,
            progress=say(name, "paper's test"),
        )
        _report(name, results[name])
    paths = list(evaluation.write_tables(results, out, "comparison"))
    trajectories = {name: {v: r.trajectory for v, r in per.items()} for name, per in results.items()}
    paths.append(evaluation.plot_responses(trajectories, os.path.join(out, "figure2.png")))
    animated = "nonlinear-deterministic" if "nonlinear-deterministic" in variants else variants[0]
    for name, per in results.items():
        gif = os.path.join(out, f"attitude_{re.sub(r'[^A-Za-z0-9_.-]+', '_', name)}.gif")
        paths.append(
            evaluation.attitude_gif(per[animated].trajectory, gif, caption=f"{name}, paper's test, {animated}")
        )

    if args.robust:
        robust = {}
        for index, (name, policy) in enumerate(policies.items()):
            print(f"[{index + 1}/{len(policies)}] {name}: {args.robust} robust episodes per variant...", flush=True)
            robust[name] = evaluation.evaluate_robust(
                policy, key, args.robust, variants, env_kwargs=env_kwargs, progress=say(name, "robust battery")
            )
        paths += evaluation.write_tables(robust, out, "robust")
    print("wrote " + ", ".join(paths))
    return 0


def _report(name: str, per_variant: dict) -> None:
    for variant, result in per_variant.items():
        cells = ", ".join(f"{m}={result.summary[m][0]:.4g}" for m in METRICS)
        print(f"{name:>15} | {variant:<24} | {cells}", flush=True)
