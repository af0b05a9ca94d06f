"""The study's plan: which agents train and run which episodes in which scenario, in what order, into which folder."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from typing import Any

import jax

from quadsim_jax import evaluation, scenarios
from quadsim_jax.agents import driver
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.config import EnvConfig
from train import distributed, flags
from train.cli import UsageError
from train.study_progress import EVALUATION, Task
from train.study_settings import StudySettings

HEADLINE = "nonlinear-deterministic"  # the variant whose metrics study.json reports at its top level
TABLE3_VARIANT = "linear-deterministic"  # the paper's Table 3: this variant, its signal metrics on phi
BASELINE = "LQR"
STRUCTURED = ("NMPC",)  # the controllers whose model has a scenario's lag, delay and saturation
RUN_FLAGS = (  # a trainer's own run settings, which the study sets for every trainer
    *("seed", "seeds", "eval_episodes", "out", "resume", "overwrite", "compilation_cache"),
    *("coordinator", "num_processes", "process_id"),
)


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


def asks_for_help(parser: argparse.ArgumentParser, tokens: list[str]) -> bool:
    """Whether `parser` takes one of `tokens` for -h, --help or an abbreviation of it (which prints help and exits)."""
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


def run_config(algo: str, settings: StudySettings, train_args: list[str]) -> RunConfig:
    """`algo`'s defaults with `train_args` and the study's seeds; UsageError for a bad flag, help or a run setting."""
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
    config = config.replace(run={"seed": settings.seed, "seeds": settings.seeds})
    try:
        config = config.validate(jax.local_device_count())
        driver.check_memory(config, distributed.share_size(config.run.seeds))
    except (TypeError, ValueError) as error:
        raise UsageError(f"--train-args {algo}: {error}") from None
    return config


def scenario_config(config: RunConfig, scenario: scenarios.Scenario) -> RunConfig:
    """`config` training on `scenario`'s env: its settings over the training env's."""
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    env = {k: v for k, v in scenario.settings.items() if k in fields}
    return config.replace(env=env, env_params={k: v for k, v in scenario.settings.items() if k not in fields})


def chosen_checkpoints(metrics: dict[str, Any], policy: str, folder: pathlib.Path) -> tuple[str, list[str]]:
    """`(kind, folders)`: every seed's best checkpoint if asked and kept for every seed, else every final one."""
    best = metrics.get("best_checkpoints") or []
    kind = "best" if policy == "best" and len(best) == len(metrics["checkpoints"]) else "final"
    paths = best if kind == "best" else metrics["checkpoints"]
    return kind, [str(folder / path) for path in paths]  # an absolute path (an older run's) stays as it is


@dataclasses.dataclass(frozen=True)
class Plan:
    """Per scenario (the nominal one first) its battery and every algorithm's config, then the classical agents."""

    settings: StudySettings
    nominal: dict[str, RunConfig]  # per algorithm, its trainer's config on the nominal env
    configs: dict[str, dict[str, RunConfig]]  # per scenario's name, per algorithm, its config on the scenario's env

    @classmethod
    def of(cls, settings: StudySettings) -> Plan:
        """The plan of `settings`; UsageError for a trainer's bad flag, before anything trains."""
        nominal = {algo: run_config(algo, settings, list(settings.train_args[algo])) for algo in settings.algos}
        configs = {s.name: {a: scenario_config(c, s) for a, c in nominal.items()} for s in settings.scenarios}
        return cls(settings, nominal, configs)

    @property
    def classical(self) -> list[str]:
        """The classical controllers every scenario evaluates, in order: the baseline, then those asked for."""
        return list(dict.fromkeys([BASELINE, *self.settings.controllers]))

    def folder(self, out: pathlib.Path, scenario: scenarios.Scenario) -> pathlib.Path:
        """Where `scenario`'s results go: the study's folder for the nominal one, else `scenarios/<name>` in it."""
        return out if scenario.name == scenarios.NOMINAL else out / "scenarios" / scenario.name

    def tasks(self, out: pathlib.Path, evaluates: bool = True) -> list[Task]:
        """In order, per scenario: each classical battery, then each algorithm's training and (`evaluates`) battery."""
        settings, tasks = self.settings, []
        for scenario in settings.scenarios:
            folder = self.folder(out, scenario)
            if evaluates:
                batteries = [folder / "classical" / f"{name}.json" for name in self.classical]
                tasks += [Task(EVALUATION, cached=path.is_file()) for path in batteries]
            for algo, config in self.configs[scenario.name].items():
                steps = config.trainer.total_steps * settings.seeds
                tasks.append(Task(algo, steps, cached=(folder / algo / "metrics.json").is_file()))
                if evaluates:
                    evaluated = (folder / algo / f"evaluation_{settings.policy}.json").is_file()
                    tasks.append(Task(EVALUATION, cached=evaluated))
        return tasks
