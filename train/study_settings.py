"""The study's command line: its parser, and the checked settings it gives, built once."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from collections.abc import Mapping
from typing import Any

from quadsim_jax import evaluation, scenarios
from quadsim_jax.agents.configs import ALGORITHMS
from quadsim_jax.controllers import CONTROLLERS
from train import distributed, flags
from train.cli import HelpFormatter, Parser, UsageError, split_list

DESCRIPTION = "`python -m train study`: many independent trainings against the classical controllers, with intervals."
POLICIES = ("best", "final")
CONTROLLER_DEFAULTS = "PID,LQR,LQG,MPC"  # the nominal study's; a scenario study adds NMPC, the model-based bound


def build_parser(command: str = "study") -> argparse.ArgumentParser:
    """The command's options."""
    parser = Parser(
        prog=f"python -m train {command}",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--algos", default="ppo,sac,apg", help=f"learned agents among {', '.join(ALGORITHMS)}")
    parser.add_argument("--seeds", type=int, default=5, help="independent trainings per algorithm")
    parser.add_argument("--seed", type=int, default=0, help="first training seed")
    parser.add_argument(
        "--controllers",
        default=None,
        help=f"classical controllers among {', '.join(CONTROLLERS)} (default: {CONTROLLER_DEFAULTS}, and NMPC "
        "with --scenarios)",
    )
    parser.add_argument(
        "--scenarios",
        default=None,
        help=f"scenarios beyond the paper among {', '.join(scenarios.NAMES)}, module:NAME of a Scenario of your own, "
        "or all: each trains and evaluates every agent on its own env (opt-in; the nominal study always runs and "
        "stays the top level)",
    )
    parser.add_argument("--episodes", type=int, default=100, help="robust-battery episodes per variant")
    parser.add_argument(
        "--policy",
        choices=POLICIES,
        default="best",
        help="each seed's checkpoint to evaluate: best (the one the trainer's held-out validation battery scored "
        "highest, never the paper's test) or final",
    )
    parser.add_argument("--eval-seed", type=int, default=0, help="key of the robust battery (the same for all)")
    parser.add_argument("--out", default=None, help="study folder (default: a new runs/study-<timestamp>)")
    parser.add_argument(
        "--train-args",
        action="append",
        default=[],
        metavar="ALGO=FLAGS",
        help="flags for one algorithm's trainer, as `python -m train ALGO` takes them, but for its run section "
        "(seeds, output, resume), which the study sets (repeatable)",
    )
    flags.add_compilation_cache_flag(parser)
    distributed.add_flags(parser)
    return parser


def default_controllers(scenarios_flag: str | None) -> str:
    """`--controllers` when not given: the nominal study's, with NMPC for a study of scenarios."""
    return CONTROLLER_DEFAULTS if scenarios_flag is None else f"{CONTROLLER_DEFAULTS},NMPC"


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """What the study's command line asks for, checked: a user mistake is a UsageError before anything runs."""

    command: str
    argv: tuple[str, ...]
    algos: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: int
    seed: int
    episodes: int
    policy: str
    eval_seed: int
    out: str | None
    scenarios: tuple[scenarios.Scenario, ...]  # the nominal one first
    with_scenarios: bool  # whether --scenarios was given: study.json then has a scenarios section
    train_args: Mapping[str, tuple[str, ...]]  # per algorithm, its trainer's flags
    compilation_cache: str
    recorded: Mapping[str, Any]  # the parsed flags, as study.json's settings record them

    @classmethod
    def from_args(cls, command: str, args: argparse.Namespace, argv: list[str] | None) -> StudySettings:
        """The settings of `args`, parsed from `argv`; raises UsageError naming a bad flag."""
        controllers_flag = default_controllers(args.scenarios) if args.controllers is None else args.controllers
        algos, controllers = split_list(args.algos), split_list(controllers_flag)
        if any(a not in ALGORITHMS for a in algos):
            raise UsageError(f"--algos must be among {', '.join(ALGORITHMS)}; got {args.algos!r}")
        if any(c not in CONTROLLERS for c in controllers):
            raise UsageError(f"--controllers must be among {', '.join(CONTROLLERS)}; got {controllers_flag!r}")
        if not algos and not controllers:
            raise UsageError("nothing to study: --algos and --controllers select none")
        if args.seeds < 2 or args.episodes < 2:
            raise UsageError(
                f"--seeds and --episodes must be at least 2 for an interval; got {args.seeds}, {args.episodes}"
            )
        try:  # every agent's battery, before anything trains
            evaluation.check_memory(args.episodes, args.seeds, advice="lower --episodes or --seeds")
        except ValueError as error:
            raise UsageError(str(error)) from None
        why = "each of the --seeds trainings needs a 32-bit key of its own"
        flags.check_seed(args.seed, "--seed", args.seeds, why)
        flags.check_seed(args.eval_seed, "--eval-seed")
        return cls(
            command=command,
            argv=tuple(argv or ()),
            algos=tuple(algos),
            controllers=tuple(controllers),
            seeds=args.seeds,
            seed=args.seed,
            episodes=args.episodes,
            policy=args.policy,
            eval_seed=args.eval_seed,
            out=args.out,
            scenarios=chosen_scenarios(args.scenarios),
            with_scenarios=args.scenarios is not None,
            train_args=_train_args(args.train_args, algos),
            compilation_cache=args.compilation_cache,
            recorded={**vars(args), "controllers": controllers_flag},
        )

    @property
    def seed_list(self) -> list[int]:
        """The training seeds, `seed` to `seed + seeds - 1`."""
        return [self.seed + i for i in range(self.seeds)]


def chosen_scenarios(text: str | None) -> tuple[scenarios.Scenario, ...]:
    """The scenarios `--scenarios` names, the nominal one first (it always runs); nominal alone for None."""
    if text is None:
        return (scenarios.get(scenarios.NOMINAL),)
    try:
        chosen = scenarios.select(split_list(text))
    except ValueError as error:
        raise UsageError(f"--scenarios: {error}") from None
    return (scenarios.get(scenarios.NOMINAL), *(s for s in chosen if s.name != scenarios.NOMINAL))


def _train_args(items: list[str], algos: list[str]) -> dict[str, tuple[str, ...]]:
    """Per algorithm of `algos`, the trainer flags of the `--train-args ALGO=FLAGS` items naming it."""
    parsed: dict[str, list[str]] = {a: [] for a in algos}
    for item in items:
        algo, equals, text = item.partition("=")
        if algo not in parsed or not equals:
            raise UsageError(f"--train-args must be ALGO=FLAGS with ALGO among {', '.join(algos)}; got {item!r}")
        try:
            parsed[algo] += shlex.split(text)
        except ValueError as error:
            raise UsageError(f"--train-args {item!r}: {error}") from None
    return {algo: tuple(tokens) for algo, tokens in parsed.items()}
