"""What every command shares: one-line usage errors (exit 2), list flags, run folders and JSON output."""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib.metadata
import json
import math
import os
import pathlib
import re
import sys
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from quadsim_jax import variants as variants_lib


class UsageError(ValueError):
    """A user mistake: reported as one line on stderr, exit status 2, nothing written."""


class TrainingDiverged(RuntimeError):
    """A training whose params turned non-finite: reported as one line on stderr, exit status 1."""


class Parser(argparse.ArgumentParser):
    """An `ArgumentParser` whose errors are `UsageError`s: one line naming the problem, no usage dump."""

    def error(self, message: str):
        """Raises `UsageError(message)`."""
        raise UsageError(f"{message} (see {self.prog} --help)")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each flag's default once, and none where the help already states it or it is unset."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, argparse.SUPPRESS) or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


def run_main(main, argv: list[str]) -> int:
    """Calls `main(argv)`; a `UsageError` becomes one line on stderr and exit status 2, a `TrainingDiverged` one
    line and exit status 1."""
    try:
        return int(main(argv) or 0)
    except UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except TrainingDiverged as error:
        print(f"error: {error}", file=sys.stderr)
        return 1


# XLA:CPU's AOT loader compares the features a cached executable was compiled with against the host's, and the
# compile side lists LLVM's x86 tuning preferences (+prefer-no-gather, +prefer-no-scatter), which no host reports:
# every load from the compilation cache logs a false mismatch (openxla/xla#44565). PjRt logs on the same loads that
# it assumes the cached executable's version compatible (jax's cache keys already hold the jax and XLA versions).
# Only those lines are dropped.
SPURIOUS_XLA_LOG = re.compile(
    rb"cpu_aot_loader\.cc:\d+\] Loading XLA:CPU AOT result\. Target machine feature \+prefer-no-(gather|scatter) "
    rb"|pjrt_executable\.cc:\d+\] Assume version compatibility\. PjRt-IFRT does not track XLA executable versions\."
)


@contextlib.contextmanager
def dropping_stderr_lines(pattern: re.Pattern[bytes] = SPURIOUS_XLA_LOG) -> Iterator[None]:
    """Routes file descriptor 2 (Python's and XLA's C++ logging alike) through a filter dropping `pattern`'s lines."""
    sys.stderr.flush()
    read_fd, write_fd = os.pipe()
    saved = os.dup(2)
    forward_fd = os.dup(saved)  # the thread's own copy: `saved` is closed on exit, maybe before the thread runs
    os.dup2(write_fd, 2)
    os.close(write_fd)

    def forward() -> None:
        with os.fdopen(read_fd, "rb") as pipe, os.fdopen(forward_fd, "wb", buffering=0) as out:
            for line in pipe:
                if not pattern.search(line):
                    out.write(line)

    thread = threading.Thread(target=forward, daemon=True)
    thread.start()
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        thread.join(timeout=10)


def split_list(text: str) -> list[str]:
    """Items of a comma-separated flag value, stripped; 'none' and empty items dropped."""
    return [item.strip() for item in text.split(",") if item.strip() and item.strip() != "none"]


def parse_variants(text: str) -> tuple[str, ...]:
    """Variant names from a comma-separated flag; raises UsageError naming the allowed ones."""
    names = split_list(text)
    try:
        selected = variants_lib.select(names)
    except ValueError as error:
        raise UsageError(f"--variants: {error}") from None
    if not selected:
        raise UsageError(f"--variants must name at least one of {', '.join(variants_lib.NAMES)}")
    return tuple(v.name for v in selected)


def run_folder(out: str | None, command: str) -> pathlib.Path:
    """`out`, or a new `runs/<command>-<timestamp>` folder (absolute path, not yet created)."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return pathlib.Path(out or os.path.join("runs", f"{command}-{stamp}")).absolute()


def versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on."""
    return {name: importlib.metadata.version(name) for name in ("jax", "brax", "flax", "optax", "quadsim-jax")}


def write_json(path: pathlib.Path, value: Any, indent: int | None = 2) -> None:
    """`value` as strict JSON at `path`, written whole or not at all: to a temporary name beside it, then renamed
    (a run killed while writing leaves the old file or none, never half of one)."""
    path = pathlib.Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(jsonable(value), indent=indent))
    os.replace(temporary, path)


def read_json(path: pathlib.Path) -> Any:
    """The JSON at `path`; raises UsageError naming the file if it is not JSON (a file some other program
    damaged: `write_json` never leaves half a file)."""
    try:
        return json.loads(pathlib.Path(path).read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise UsageError(f"{path} is not readable JSON ({error}); delete it to recompute it") from None


def jsonable(value: Any) -> Any:
    """`value` with NumPy scalars made plain and non-finite floats made `None` (strict JSON)."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value
