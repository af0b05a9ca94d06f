"""A trainer's run folder: claimed with its config and manifest, continued in place, or started from a checkpoint."""

from __future__ import annotations

import pathlib

import jax

from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import SECTIONS, RunConfig
from train import distributed, flags
from train.cli import MARKER, UsageError, claim_run_folder, read_json, run_kind, write_json
from train.training import EVALUATION_SETTINGS

RESTORE_CONFIG = "restore the run's config.json (every checkpoint holds a copy, run_config.json) or start a new run"


def start_run_folder(out: pathlib.Path, config: RunConfig, options: flags.RunOptions) -> None:
    """On process 0: claims `out` (`claim_run_folder`) and writes `config.json` and `run.json` (options, versions)."""
    if distributed.is_main():
        claim_run_folder(out, config.algo, overwrite=options.overwrite, resume=options.resume == str(out))
        write_json(out / "config.json", config.to_dict())
        manifest = {**options.manifest(), "processes": distributed.process_count()}
        write_json(out / "run.json", manifest)


def is_run_folder(path: pathlib.Path) -> bool:
    """Whether `--resume path` names a run folder (to continue in place) rather than a checkpoint."""
    return run_kind(path) is not None or (path / "run.json").is_file()


def continuing(command: str, config: RunConfig, options: flags.RunOptions, given: set[str]):
    """`--resume RUN_FOLDER`'s config and options, from its own config.json; UsageError where it cannot go on as is."""
    folder = pathlib.Path(options.resume).absolute()
    if options.out is not None and pathlib.Path(options.out).absolute() != folder:
        raise UsageError(f"--resume {folder} continues that run in place; drop --out or give the same folder")
    if run_kind(folder) is None:
        raise UsageError(f"--resume {folder} is not a run folder this package wrote (no {MARKER}); nothing to continue")
    if (folder / "metrics.json").is_file():
        raise UsageError(f"--resume {folder} is a finished run; nothing to continue (--overwrite retrains it)")
    path = folder / "config.json"
    data = read_json(path, advice=RESTORE_CONFIG)
    try:
        stored = RunConfig.from_dict(data).validate(jax.local_device_count())
    except (TypeError, ValueError) as error:
        raise UsageError(f"--resume {path}: {error}; {RESTORE_CONFIG}") from None
    if stored.algo != command:
        raise UsageError(
            f"--resume {folder} holds a run of {stored.algo}; continue it with python -m train {stored.algo}"
        )
    new, old = config.to_dict(), stored.to_dict()
    changed = sorted(
        name
        for section in SECTIONS
        for name in {*new[section], *old[section]} & given
        if new[section].get(name) != old[section].get(name) and not (section == "run" and name in EVALUATION_SETTINGS)
    )
    if changed:
        names = ", ".join("--" + name.replace("_", "-") for name in changed)
        raise UsageError(f"--resume {folder} continues that run with its own config; {names} would change it")
    evaluation = {name: getattr(config.run, name) for name in EVALUATION_SETTINGS if name in given}
    stored = stored.replace(run=evaluation)
    return stored, options._replace(out=str(folder), resume=str(folder))


def initial_params(command: str, config: RunConfig, path: str) -> AgentParams:
    """`--resume CHECKPOINT`'s params, to start every seed from; UsageError for another algorithm or network."""
    try:
        resumed = checkpoint.load(path)
    except ValueError as error:
        raise UsageError(f"--resume: {error}") from None
    if resumed.algo != command:
        raise UsageError(f"--resume must name a {command} checkpoint; {path} holds a {resumed.algo} one")
    if resumed.config is not None and resumed.config.network != config.network:
        raise UsageError(
            f"--resume {path} holds networks of other settings ({resumed.config.network}) than this run's "
            f"({config.network}); give the network flags it was trained with"
        )
    return resumed.params
