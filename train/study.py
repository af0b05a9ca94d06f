"""`python -m train study`: many independent trainings against the classical controllers, with intervals.

Every learned algorithm trains `--seeds` seeds (in one program over all local devices) into `<out>/<algo>/`,
a run folder like `python -m train <algo>` writes. Every agent (each seed's best checkpoint by the trainer's
held-out validation battery, or its final one: `--policy`; all seeds of an algorithm in one program) and every
classical controller then runs the same episodes: the paper's test on the four variants and a robust battery
of `--episodes` episodes per variant (random references, initial attitudes and noise, one key for all agents:
paired). A rerun into the same `--out` skips what is finished.

`study.json`: per agent its kind, the paper's test per metric (values per seed, mean and Student-t 95 % CI;
the interquartile mean with a percentile-bootstrap CI), the robust battery's total reward (mean and t CI over
seeds for learned agents, over episodes for classical ones) and the probability that it beats LQR on the paired
battery (with a bootstrap CI over the pairs). `study.md`: Table 3 with intervals beside the paper's own rows.
`study.png`: the per-seed rewards and the step responses with their CI bands.

`--scenarios` adds the same per scenario of `quadsim_jax.scenarios` (the nominal study always runs): every agent
trains into `<out>/scenarios/<name>/` on the scenario's env and runs its step test and battery there, every classical
controller designed on the nominal model (NMPC with the scenario's lag, delay and saturation in its model);
`study.json["scenarios"]`, a table per scenario and a summary in `study.md`, and `scenarios.png`.

Over the processes of a `jax.distributed` run (`--coordinator`, `--num-processes`, `--process-id`; see
`train.distributed`) each process trains its share of every algorithm's seeds; process 0 gathers them,
evaluates every agent and alone writes the study.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shlex
import time
from typing import Any

import jax
import numpy as np

from quadsim_jax import evaluation, scenarios
from quadsim_jax.agents import checkpoint, driver
from quadsim_jax.agents.configs import ALGORITHMS, RunConfig
from quadsim_jax.config import EnvConfig
from quadsim_jax.controllers import CONTROLLERS
from quadsim_jax.evaluation.metrics import METRICS
from train import distributed, flags, study_cache, study_report, study_stats, trainers
from train.cli import (
    HelpFormatter,
    Parser,
    UsageError,
    claim_run_folder,
    read_json,
    run_folder,
    run_main,
    set_resume_advice,
    split_list,
    write_json,
)

HEADLINE = "nonlinear-deterministic"  # the variant whose metrics study.json reports at its top level
TABLE3_VARIANT = "linear-deterministic"  # the paper's Table 3: this variant, its signal metrics on phi
BASELINE = "LQR"
POLICIES = ("best", "final")
CONTROLLER_DEFAULTS = "PID,LQR,LQG,MPC"  # the nominal study's; a scenario study adds NMPC, the model-based bound
STRUCTURED = ("NMPC",)  # the controllers whose model has a scenario's lag, delay and saturation


@dataclasses.dataclass(frozen=True)
class Battery:
    """The episodes `battery` runs: the paper's variants with extra env keywords, stored under `names`."""

    variants: tuple[str, ...]
    env_kwargs: dict[str, Any]
    names: tuple[str, ...]  # one per variant: the keys of the results
    headline: str  # the name whose metrics and responses lead
    table3: str  # the name whose signal metrics on phi make Table 3

    @classmethod
    def of(cls, scenario: scenarios.Scenario) -> Battery:
        """The nominal study's four variants, or a scenario's own env under its name."""
        if scenario.name == scenarios.NOMINAL:
            return cls(evaluation.ALL_VARIANTS, {}, evaluation.ALL_VARIANTS, HEADLINE, TABLE3_VARIANT)
        return cls((scenario.variant,), scenario.env_kwargs, (scenario.name,), scenario.name, scenario.name)


def build_parser(command: str = "study") -> argparse.ArgumentParser:
    """The command's options."""
    parser = Parser(
        prog=f"python -m train {command}", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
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


class Clock:
    """Progress lines: what runs, done/total, elapsed and an estimate of the time left."""

    def __init__(self, total: int):
        self.total, self.done, self.start = total, 0, time.perf_counter()

    def say(self, what: str) -> None:
        """Prints `what` with the progress so far."""
        elapsed = time.perf_counter() - self.start
        left = f", ~{elapsed / self.done * (self.total - self.done):.0f} s left" if self.done else ""
        print(f"[study {self.done}/{self.total}, {elapsed:.0f} s{left}] {what}", flush=True)

    def tick(self) -> None:
        """Counts one unit of work as done."""
        self.done += 1


RUN_FLAGS = (  # a trainer's own run settings, which the study sets for every trainer
    *("seed", "seeds", "eval_episodes", "out", "resume", "overwrite", "compilation_cache"),
    *("coordinator", "num_processes", "process_id"),
)


def asks_for_help(parser: argparse.ArgumentParser, tokens: list[str]) -> bool:
    """Whether `parser` would take one of `tokens` for its help flag, which prints the help and exits: -h,
    --help or an abbreviation of it that names no other flag (argparse takes unique prefixes)."""
    options = [option for action in parser._actions for option in action.option_strings]
    for token in tokens:
        if token == "--":  # all that follows is positional
            return False
        name = token.split("=", 1)[0]
        if name == "-h" or (name.startswith("-h") and not name.startswith("--")):  # -h alone or in a cluster
            return True
        if name.startswith("--") and len(name) > 2 and [o for o in options if o.startswith(name)] == ["--help"]:
            return True
    return False


def run_config(algo: str, args, train_args: list[str]) -> RunConfig:
    """`algo`'s run config: its defaults, `train_args` (flags of `python -m train <algo>`) and the study's seeds;
    raises UsageError for a bad flag, a request for help (which would print it and exit) or one of the run's own
    settings, which the study sets."""
    parser = flags.build_parser(algo)
    if asks_for_help(parser, train_args):
        raise UsageError(
            f"--train-args {algo}: -h/--help would print the trainer's help and stop the study; run "
            f"python -m train {algo} --help for it"
        )
    try:
        given = [name for name in RUN_FLAGS if name in flags.given_flags(algo, train_args)]
    except UsageError as error:
        raise UsageError(f"--train-args {algo}: {error}") from None
    if given:
        names = ", ".join("--" + name.replace("_", "-") for name in given)
        raise UsageError(f"--train-args must leave the run's own settings to the study; {algo}'s sets {names}")
    config = flags.run_config(algo, parser.parse_args(train_args))
    config = config.replace(run={"seed": args.seed, "seeds": args.seeds})
    try:
        config = config.validate(jax.local_device_count())
        driver.check_memory(config, distributed.share_size(config.run.seeds))
    except (TypeError, ValueError) as error:
        raise UsageError(f"--train-args {algo}: {error}") from None
    return config


def train_algo(config: RunConfig, args, folder: pathlib.Path) -> dict[str, Any] | None:
    """`python -m train <algo>`'s training of every seed into `folder`, without its paper's test (`battery` runs
    the study's); its metrics (reused if the folder holds a finished run, of the same config: `check_settings`).

    Every process trains its share; process 0 (which alone decides whether to reuse) returns the metrics, the
    other processes None."""
    if distributed.broadcast((folder / "metrics.json").is_file()):
        if not distributed.is_main():
            return None
        return study_cache.training_metrics(folder / "metrics.json")
    devices = len(driver.local_devices(config.trainer.max_devices_per_host))
    options = flags.RunOptions(str(folder), str(folder), args.compilation_cache, devices)  # goes on if unfinished
    trainers.start_run_folder(folder, config, options)
    summary = trainers.train_and_evaluate(config, folder, paper_test=False)
    return None if summary is None else read_json(folder / "metrics.json")


EVALUATION_SETTINGS = ("episodes", "eval_seed")  # what the cached batteries depend on


def check_settings(args, configs: dict[str, RunConfig], out: pathlib.Path) -> None:
    """Refuses to resume a study in `out` under other settings than it was started with (the finished trainings'
    configs, the battery's episodes and key, on which the cached results depend); records the latter."""
    for algo, config in configs.items():
        folder = out / algo
        if (folder / "config.json").is_file() and read_json(folder / "config.json") != config.to_dict():
            raise UsageError(
                f"--out holds a {algo} training of another config ({folder / 'config.json'}); resume the study with "
                "the settings it was started with, or give a new --out"
            )
    path = out / "evaluation_settings.json"
    settings = {name: getattr(args, name) for name in EVALUATION_SETTINGS}
    if path.is_file() and read_json(path) != settings:
        raise UsageError(
            f"--out holds a study evaluated with {read_json(path)}, not {settings}; resume it with "
            "those settings, or give a new --out"
        )
    write_json(path, settings, indent=None)


def train_seconds(metrics: dict[str, Any]) -> float:
    """Wall time of the training: the slowest process's (each trains its seeds at once)."""
    return float(max(metrics["train_wall_s"]))


def chosen_checkpoints(metrics: dict[str, Any], policy: str, folder: pathlib.Path) -> tuple[str, list[str]]:
    """`(kind, folders)`: every seed's best checkpoint if asked and kept for every seed, else its final one (the
    paths of the run in `folder`, which `metrics.json` stores relative to it)."""
    best = metrics.get("best_checkpoints") or []
    kind = "best" if policy == "best" and len(best) == len(metrics["checkpoints"]) else "final"
    paths = best if kind == "best" else metrics["checkpoints"]
    return kind, [str(folder / path) for path in paths]  # an absolute path (an older run's) stays as it is


def battery(name: str, agent, args, folder: pathlib.Path, episodes: Battery) -> dict[str, Any]:
    """Paper's test and robust battery of a classical controller (designed on the nominal model:
    `scenarios.nominal_design`) or of a learned agent's checkpoints (a list of folders, one per seed, evaluated
    in one program per variant), cached in `folder/<name>.json`."""
    path = folder / f"{name}.json"
    if path.is_file():
        needed = {*METRICS, *map(study_stats.table3_key, METRICS)}
        return study_cache.battery(path, episodes.names, needed, args.episodes)
    key = jax.random.PRNGKey(args.eval_seed)
    where = {"variants": episodes.variants, "env_kwargs": episodes.env_kwargs}
    if isinstance(agent, list):
        policy_of, params = checkpoint.load_population(agent)
        paper = evaluation.evaluate_population(policy_of, params, key, timing_repeats=1, **where)
        robust = evaluation.evaluate_robust_population(policy_of, params, key, args.episodes, **where)
        members = list(zip(evaluation.members(paper), evaluation.members(robust)))
    else:
        structure = name in STRUCTURED
        design = lambda env: agent(scenarios.nominal_design(env, structure))  # noqa: E731
        members = [
            (
                evaluation.evaluate(design, key, timing_repeats=1, **where),
                evaluation.evaluate_robust(design, key, args.episodes, **where),
            )
        ]
    named = dict(zip(episodes.variants, episodes.names))
    lead = episodes.variants[episodes.names.index(episodes.headline)]
    result = {
        "paper": [
            {named[v]: {k: np.asarray(x).tolist() for k, x in r.metrics.items()} for v, r in p.items()}
            for p, _ in members
        ],
        "robust": [
            {named[v]: np.asarray(r.metrics["total_reward"]).tolist() for v, r in b.items()} for _, b in members
        ],
        "responses": [np.asarray(p[lead].trajectory.x).tolist() for p, _ in members],
        "time": np.asarray(members[0][0][lead].trajectory.time).tolist(),
    }
    folder.mkdir(parents=True, exist_ok=True)
    write_json(path, result, indent=None)
    return result


def main(command: str = "study", argv: list[str] | None = None) -> int:
    """Runs (or resumes) the study and writes study.json, study.md and study.png."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str] | None) -> int:
    args = build_parser(command).parse_args(argv)
    with distributed.session(args):  # before anything starts JAX
        return _run(command, args, argv)


def scenario_config(config: RunConfig, scenario: scenarios.Scenario) -> RunConfig:
    """`config` training on `scenario`'s env: its settings over the training env's."""
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    env = {k: v for k, v in scenario.settings.items() if k in fields}
    return config.replace(env=env, env_params={k: v for k, v in scenario.settings.items() if k not in fields})


def chosen_scenarios(text: str | None) -> tuple[scenarios.Scenario, ...]:
    """The scenarios `--scenarios` names, the nominal one first (it always runs); nominal alone for None."""
    if text is None:
        return (scenarios.get(scenarios.NOMINAL),)
    try:
        chosen = scenarios.select(split_list(text))
    except ValueError as error:
        raise UsageError(f"--scenarios: {error}") from None
    return (scenarios.get(scenarios.NOMINAL), *(s for s in chosen if s.name != scenarios.NOMINAL))


def study_scenario(
    episodes: Battery, configs: dict[str, RunConfig], args, controllers: list[str], folder: pathlib.Path, clock: Clock
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Trains every algorithm of `configs` into `folder` and evaluates every agent and LQR on `episodes`:
    `(agents, runs)`, the study.json entries and the raw batteries (for the figure)."""
    folder.mkdir(parents=True, exist_ok=True)
    check_settings(args, configs, folder)
    names = list(dict.fromkeys([BASELINE, *controllers]))
    where = "" if episodes.headline == HEADLINE else f" under {episodes.headline}"
    classical = {}
    for name in names:
        clock.say(f"evaluating {name}{where} on the paper's test and {args.episodes} x {len(episodes.names)} episodes")
        classical[name] = battery(name, CONTROLLERS[name], args, folder / "classical", episodes)
        clock.tick()
    learned, seconds, policies = {}, {}, {}
    for algo, config in configs.items():
        clock.say(f"training {algo}{where} ({args.seeds} seeds)")
        metrics = train_algo(config, args, folder / algo)
        seconds[algo] = train_seconds(metrics)
        clock.tick()
        policies[algo], folders = chosen_checkpoints(metrics, args.policy, folder / algo)
        clock.say(f"evaluating {algo}'s {args.seeds} {policies[algo]} policies{where}")
        learned[algo] = battery(f"evaluation_{policies[algo]}", folders, args, folder / algo, episodes)
        clock.tick()
    baseline = classical[BASELINE]
    agents = {
        algo: {**study_stats.agent_summary("learned", run, baseline, seconds[algo], episodes), "policy": policies[algo]}
        for algo, run in learned.items()
    }
    agents.update(
        {n: study_stats.agent_summary("classical", classical[n], baseline, None, episodes) for n in controllers}
    )
    if controllers:  # the question of a scenario: does a learned agent beat every classical controller?
        best = max(controllers, key=lambda n: agents[n]["robust"]["total_reward"]["mean"])
        for algo, run in learned.items():
            agents[algo]["robust"]["versus_best_classical"] = {
                "agent": best,
                **study_stats.paired("learned", run, classical[best], episodes),
            }
    return agents, {**learned, **{n: classical[n] for n in controllers}}


def default_controllers(scenarios_flag: str | None) -> str:
    """`--controllers` when not given: the nominal study's, with NMPC for a study of scenarios."""
    return CONTROLLER_DEFAULTS if scenarios_flag is None else f"{CONTROLLER_DEFAULTS},NMPC"


def _run(command: str, args, argv: list[str] | None = None) -> int:
    if args.controllers is None:  # not given; an empty one ('' or 'none') selects no classical controller
        args.controllers = default_controllers(args.scenarios)
    algos = split_list(args.algos)
    controllers = split_list(args.controllers)
    if any(a not in ALGORITHMS for a in algos):
        raise UsageError(f"--algos must be among {', '.join(ALGORITHMS)}; got {args.algos!r}")
    if any(c not in CONTROLLERS for c in controllers):
        raise UsageError(f"--controllers must be among {', '.join(CONTROLLERS)}; got {args.controllers!r}")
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
    flags.check_seed(args.seed, "--seed", args.seeds, "each of the --seeds trainings needs a 32-bit key of its own")
    flags.check_seed(args.eval_seed, "--eval-seed")
    chosen = chosen_scenarios(args.scenarios)
    train_args: dict[str, list[str]] = {a: [] for a in algos}
    for item in args.train_args:
        algo, equals, text = item.partition("=")
        if algo not in train_args or not equals:
            raise UsageError(f"--train-args must be ALGO=FLAGS with ALGO among {', '.join(algos)}; got {item!r}")
        try:
            train_args[algo] += shlex.split(text)
        except ValueError as error:
            raise UsageError(f"--train-args {item!r}: {error}") from None
    nominal = {algo: run_config(algo, args, train_args[algo]) for algo in algos}  # bad flags fail before training
    configs = {s.name: {a: scenario_config(c, s) for a, c in nominal.items()} for s in chosen}
    flags.use_compilation_cache(args.compilation_cache)
    out = pathlib.Path(distributed.broadcast(str(run_folder(args.out, command))))  # process 0's folder
    folders = {s.name: out if s.name == scenarios.NOMINAL else out / "scenarios" / s.name for s in chosen}
    if not distributed.is_main():  # trains its share of every algorithm's seeds; process 0 does the rest
        clock, seeds = Clock(len(algos) * len(chosen)), [args.seed + i for i in range(args.seeds)]
        for scenario in chosen:
            for algo, config in configs[scenario.name].items():
                clock.say(f"training {algo} ({scenario.name}){distributed.describe(seeds)}")
                train_algo(config, args, folders[scenario.name] / algo)
                clock.tick()
        clock.say("done; process 0 evaluates the agents and writes the study")
        return 0
    claim_run_folder(out, command, resume=True, can_overwrite=False)
    again = [*(argv or []), *([] if args.out else ["--out", str(out)])]
    set_resume_advice(f"python -m train {command} {shlex.join(again)} goes on where it stopped")
    print(f"study of {', '.join([*algos, *controllers])}: results in {out}", flush=True)
    clock = Clock(len(chosen) * (2 * len(algos) + len(set([BASELINE, *controllers]))))
    results = {
        s.name: study_scenario(Battery.of(s), configs[s.name], args, controllers, folders[s.name], clock)
        for s in chosen
    }
    agents, runs = results[scenarios.NOMINAL]
    settings = {**vars(args), "train_configs": {algo: config.to_dict() for algo, config in nominal.items()}}
    study = {"settings": settings, "agents": agents}
    if args.scenarios is not None:
        study["scenarios"] = {
            s.name: {
                "title": s.title,
                "description": s.description,
                "settings": dict(s.settings),
                "structured_controllers": [n for n in controllers if n in STRUCTURED],
                "agents": results[s.name][0],
            }
            for s in chosen
        }
    write_json(out / "study.json", study)
    study_report.write_markdown(study, out / "study.md")
    study_report.write_figure(study, runs, out / "study.png")
    if "scenarios" in study:
        study_report.write_scenarios_figure(study, out / "scenarios.png")
    clock.say(f"done; {out / 'study.md'}")
    print((out / "study.md").read_text())
    return 0
