"""The flags of `python -m train {ppo,sac,apg}`, one per `RunConfig` field, and the config parsed flags give."""

from __future__ import annotations

import argparse
import dataclasses
import os
from typing import Any, NamedTuple

from quadsim_jax.agents.configs import SEED_LIMIT, RunConfig, help_text
from quadsim_jax.config import FIELD_RANGES, PARAM_DEFAULTS
from train import distributed
from train.cli import HelpFormatter, Parser, UsageError, versions

SECTION_TITLES = {
    "run": "run",
    "trainer": "{algo} hyperparameters (RunConfig.trainer)",
    "network": "networks (RunConfig.network)",
    "env": "training environment (RunConfig.env, an EnvConfig)",
    "env_params": "physical parameters (RunConfig.env_params, EnvParams overrides)",
}


class RunOptions(NamedTuple):
    """What a run's command line says beyond its `RunConfig`: where, from what, on how many devices."""

    out: str | None
    resume: str | None
    compilation_cache: str
    devices: int
    overwrite: bool = False

    def manifest(self) -> dict[str, Any]:
        """`run.json`'s content: these options and the installed versions."""
        options = {"resume": self.resume, "compilation_cache": self.compilation_cache, "devices": self.devices}
        return {**options, "versions": versions()}


def check_seed(seed: int, flag: str, count: int = 1, why: str = "") -> None:
    """UsageError unless `seed` to `seed + count - 1` are in [0, 2**32), each a key of its own."""
    if not 0 <= seed <= SEED_LIMIT - count:
        high = "2**32 - 1" if count == 1 else f"2**32 - {count:,d}"
        because = why or "keys are jax.random.PRNGKey(seed), 32 bits"
        raise UsageError(f"{flag} must be in [0, {high}] ({because}); got {seed}")


def check_at_least(value: int, flag: str, low: int, what: str) -> None:
    """Raises UsageError unless `value` >= `low`, saying what the flag counts."""
    if value < low:
        raise UsageError(f"{flag} must be at least {low} ({what}); got {value}")


def default_compilation_cache() -> str:
    """`$JAX_COMPILATION_CACHE_DIR` if set, else `$XDG_CACHE_HOME/quadsim_jax/jax` (`~/.cache/...`)."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "quadsim_jax", "jax")


def add_compilation_cache_flag(group) -> None:
    """`--compilation-cache DIR` (default `default_compilation_cache()`; '' turns it off)."""
    group.add_argument(
        "--compilation-cache",
        default=default_compilation_cache(),
        help="folder of JAX's persistent compilation cache ('' turns it off): a rerun skips most compilation",
    )


CACHED_COMPILE_SECONDS = 0.1  # JAX caches programs that took this long to compile (its default, 1 s, misses most)


def use_compilation_cache(folder: str) -> None:
    """Turns JAX's persistent compilation cache on in `folder` in place of any other ('' turns it off)."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    compilation_cache.reset_cache()  # JAX opens its cache once: one it opened already gives way to this folder
    jax.config.update("jax_compilation_cache_dir", folder or None)
    jax.config.update("jax_enable_compilation_cache", bool(folder))
    if folder and "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHED_COMPILE_SECONDS)


def build_parser(algo: str) -> argparse.ArgumentParser:
    """The argument parser of `python -m train <algo>`: every field of `RunConfig.default(algo)` is a flag."""
    parser = Parser(
        prog=f"python -m train {algo}",
        usage=f"python -m train {algo} [options]",
        description=f"Train {algo.upper()} on QuadSim, then run the paper's test on its four variants.",
        formatter_class=HelpFormatter,
    )
    default = RunConfig.default(algo)
    run = parser.add_argument_group(SECTION_TITLES["run"])
    _add_section(run, default.run)
    run.add_argument("--out", default=None, help="results folder (default: runs/<algo>-<timestamp>)")
    run.add_argument(
        "--resume",
        default=None,
        metavar="PATH",
        help="an unfinished run folder to continue from its last snapshot (in place, with its config), or a "
        "checkpoint folder to start every seed of a new run from",
    )
    run.add_argument("--overwrite", action="store_true", help="replace the run that --out holds (refused without it)")
    add_compilation_cache_flag(run)
    distributed.add_flags(parser)
    for name in ("trainer", "network", "env"):
        _add_section(parser.add_argument_group(SECTION_TITLES[name].format(algo=algo)), getattr(default, name))
    params = parser.add_argument_group(SECTION_TITLES["env_params"])
    for name, value in {**PARAM_DEFAULTS, **default.env_params}.items():
        nargs = "+" if isinstance(value, tuple) else None
        text = f"{FIELD_RANGES[name].allowed()} (default: {value})"
        params.add_argument(_flag(name), type=float, nargs=nargs, default=None, metavar="X", help=text)
    return parser


def _add_section(group, section: Any) -> None:
    for field in dataclasses.fields(section):
        default = getattr(section, field.name)
        spec = FIELD_RANGES.get(field.name)
        text = help_text(field) or _env_help(field.name)
        choices = field.metadata.get("choices") or (spec.choices if spec else ())
        if choices:
            text = f"{text}, one of {', '.join(choices)}" if text else f"one of {', '.join(choices)}"
        text = text.replace("%", "%%")  # argparse formats help with %
        if isinstance(default, bool):
            group.add_argument(_flag(field.name), action=argparse.BooleanOptionalAction, default=default, help=text)
        elif isinstance(default, tuple):
            group.add_argument(_flag(field.name), type=int, nargs="+", default=list(default), metavar="N", help=text)
        else:
            group.add_argument(_flag(field.name), type=type(default), default=default, help=text)


def _env_help(name: str) -> str:
    spec = FIELD_RANGES.get(name)
    return "" if spec is None or spec.kind in ("bool", "choice") else spec.allowed()


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def run_config(algo: str, args: argparse.Namespace) -> RunConfig:
    """The `RunConfig` of parsed flags (not yet validated; `resolve` validates it)."""
    values = vars(args)
    default = RunConfig.default(algo)
    sections = {
        name: {f.name: values[f.name] for f in dataclasses.fields(getattr(default, name))}
        for name in ("trainer", "network", "env", "run")
    }
    try:
        config = default.replace(**sections)
    except (TypeError, ValueError) as error:  # EnvConfig checks its fields when built
        raise UsageError(str(error)) from None
    params = {name: values[name] for name in PARAM_DEFAULTS if values[name] is not None}
    return dataclasses.replace(config, env_params={**default.env_params, **params})


def given_flags(algo: str, argv: list[str]) -> set[str]:
    """The destinations of the flags that `argv` gives explicitly (whatever their values)."""
    parser = build_parser(algo)
    unset = object()
    names = [action.dest for action in parser._actions if action.dest != "help"]
    parser.set_defaults(**dict.fromkeys(names, unset))
    return {name for name, value in vars(parser.parse_args(argv)).items() if value is not unset}


def resolve(algo: str, args: argparse.Namespace, devices: int) -> tuple[RunConfig, RunOptions]:
    """The run's validated config and options; raises UsageError naming the field of a bad setting."""
    config = run_config(algo, args)
    try:
        config.validate(devices)
    except (TypeError, ValueError) as error:
        raise UsageError(str(error)) from None
    devices = config.trainer.devices_used(devices)
    return config, RunOptions(args.out, args.resume, args.compilation_cache, devices, args.overwrite)
