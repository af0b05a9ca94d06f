"""`python -m train study`: many independent trainings against the classical controllers, with intervals."""

from __future__ import annotations

import pathlib
import shlex
from typing import Any

from quadsim_jax import evaluation, scenarios
from quadsim_jax.agents import driver
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.controllers import CONTROLLERS
from train import distributed, flags, study_cache, study_report, study_stats, trainer_folders, trainers
from train.cli import claim_run_folder, read_json, run_folder, run_main, set_resume_advice, write_json
from train.study_plan import BASELINE, HEADLINE, STRUCTURED, Battery, Plan, chosen_checkpoints, scenario_config
from train.study_progress import Clock
from train.study_settings import StudySettings, build_parser

__all__ = ["Battery", "evaluation", "main", "scenario_config"]  # the plan's pieces tests/core reads through here


def main(command: str = "study", argv: list[str] | None = None) -> int:
    """Runs (or resumes) the study and writes study.json, study.md and study.png."""
    return run_main(lambda a: _main(command, a), argv)


def _main(command: str, argv: list[str] | None) -> int:
    args = build_parser(command).parse_args(argv)
    with distributed.session(args):  # before anything starts JAX
        return run(StudySettings.from_args(command, args, argv))


def run(settings: StudySettings) -> int:
    """The study of `settings`: process 0 trains its share, evaluates every agent and writes the study."""
    plan = Plan.of(settings)  # a trainer's bad flags fail before anything trains
    flags.use_compilation_cache(settings.compilation_cache)
    out = pathlib.Path(distributed.broadcast(str(run_folder(settings.out, settings.command))))  # process 0's folder
    if not distributed.is_main():
        return _train_share(plan, out)
    command = settings.command
    claim_run_folder(out, command, resume=True, can_overwrite=False)
    again = [*settings.argv, *([] if settings.out else ["--out", str(out)])]
    set_resume_advice(f"python -m train {command} {shlex.join(again)} goes on where it stopped")
    print(f"study of {', '.join([*settings.algos, *settings.controllers])}: results in {out}", flush=True)
    clock = Clock(plan.tasks(out))
    results = {s.name: study_scenario(plan, s, plan.folder(out, s), clock) for s in settings.scenarios}
    agents, runs = results[scenarios.NOMINAL]
    train_configs = {algo: config.to_dict() for algo, config in plan.nominal.items()}
    study = {"settings": {**settings.recorded, "train_configs": train_configs}, "agents": agents}
    if settings.with_scenarios:
        study["scenarios"] = {
            s.name: {
                "title": s.title,
                "description": s.description,
                "settings": dict(s.settings),
                "structured_controllers": [n for n in settings.controllers if n in STRUCTURED],
                "agents": results[s.name][0],
            }
            for s in settings.scenarios
        }
    write_json(out / "study.json", study)
    study_report.write_markdown(study, out / "study.md")
    study_report.write_figure(study, runs, out / "study.png")
    if "scenarios" in study:
        study_report.write_scenarios_figure(study, out / "scenarios.png")
    clock.say(f"done; {out / 'study.md'}")
    print((out / "study.md").read_text())
    return 0


def _train_share(plan: Plan, out: pathlib.Path) -> int:
    """A process other than 0: trains its share of every algorithm's seeds; process 0 does the rest."""
    clock = Clock(plan.tasks(out, evaluates=False))
    for scenario in plan.settings.scenarios:
        for algo, config in plan.configs[scenario.name].items():
            clock.say(f"training {algo} ({scenario.name}){distributed.describe(plan.settings.seed_list)}")
            train_algo(config, plan.settings, plan.folder(out, scenario) / algo)
            clock.tick()
    clock.say("done; process 0 evaluates the agents and writes the study")
    return 0


def study_scenario(
    plan: Plan, scenario: scenarios.Scenario, folder: pathlib.Path, clock: Clock
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Trains every algorithm into `folder` and runs every agent's battery: the study.json entries and the runs."""
    settings, configs, episodes = plan.settings, plan.configs[scenario.name], Battery.of(scenario)
    folder.mkdir(parents=True, exist_ok=True)
    study_cache.check_settings(settings, configs, folder)
    where = "" if episodes.headline == HEADLINE else f" under {episodes.headline}"
    classical = {}
    for name in plan.classical:
        clock.say(
            f"evaluating {name}{where} on the paper's test and {settings.episodes} x {len(episodes.names)} episodes"
        )
        classical[name] = study_cache.battery(
            name, CONTROLLERS[name], settings, folder / "classical", episodes, structured=name in STRUCTURED
        )
        clock.tick()
    learned, seconds, policies = {}, {}, {}
    for algo, config in configs.items():
        clock.say(f"training {algo}{where} ({settings.seeds} seeds)")
        metrics = train_algo(config, settings, folder / algo)
        seconds[algo] = train_seconds(metrics)
        clock.tick()
        policies[algo], folders = chosen_checkpoints(metrics, settings.policy, folder / algo)
        clock.say(f"evaluating {algo}'s {settings.seeds} {policies[algo]} policies{where}")
        learned[algo] = study_cache.battery(f"evaluation_{policies[algo]}", folders, settings, folder / algo, episodes)
        clock.tick()
    controllers = list(settings.controllers)
    agents = study_stats.scenario_agents(learned, classical, seconds, policies, controllers, BASELINE, episodes)
    return agents, {**learned, **{n: classical[n] for n in controllers}}


def train_algo(config: RunConfig, settings: StudySettings, folder: pathlib.Path) -> dict[str, Any] | None:
    """`python -m train <algo>` into `folder` (a finished run reused) bar its paper's test: its metrics on process 0."""
    if distributed.broadcast((folder / "metrics.json").is_file()):
        if not distributed.is_main():
            return None
        return study_cache.training_metrics(folder / "metrics.json")
    devices = len(driver.local_devices(config.trainer.max_devices_per_host))
    options = flags.RunOptions(str(folder), str(folder), settings.compilation_cache, devices)  # goes on if unfinished
    trainer_folders.start_run_folder(folder, config, options)
    summary = trainers.train_and_evaluate(config, folder, paper_test=False)
    return None if summary is None else read_json(folder / "metrics.json")


def train_seconds(metrics: dict[str, Any]) -> float:
    """Wall time of the training: the slowest process's (each trains its seeds at once)."""
    return float(max(metrics["train_wall_s"]))
