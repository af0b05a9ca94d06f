"""What every command shares: one-line usage errors (exit 2), list flags, run folders and JSON output."""

from __future__ import annotations

import argparse
import contextlib
import datetime
import errno
import fcntl
import importlib.metadata
import json
import math
import os
import pathlib
import re
import shutil
import sys
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np

from quadsim_jax import files
from quadsim_jax import variants as variants_lib


class UsageError(ValueError):
    """A user mistake: reported as one line on stderr, exit status 2, nothing written."""


class RunFailed(RuntimeError):
    """A run that cannot go on (a peer process lost, a start-up that timed out): one line on stderr, exit status 1."""


class TrainingDiverged(RunFailed):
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
    """Calls `main(argv)`: a usage error (exit 2), failure (1) or Ctrl-C (130) one line saying how to go on."""
    try:
        return int(main(argv) or 0)
    except UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except RunFailed as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"error: interrupted; {_resume_advice[0]}", file=sys.stderr)
        return 130
    except OSError as error:
        where = f" ({error.filename})" if error.filename else ""
        print(f"error: {error.strerror or error}{where}; {_resume_advice[0]}", file=sys.stderr)
        return 1
    except Exception as error:
        if "RESOURCE_EXHAUSTED" not in str(error):
            raise
        first = str(error).strip().splitlines()[0]
        print(f"error: out of memory ({first}); {_resume_advice[0]}", file=sys.stderr)
        return 1
    finally:
        release_locks()
        set_resume_advice(RERUN_ADVICE)


RERUN_ADVICE = "nothing was finished: run the command again"
_resume_advice = [RERUN_ADVICE]


def set_resume_advice(text: str) -> None:
    """What `run_main` says to do after an interrupt or a failed write from now on (the command that goes on)."""
    _resume_advice[0] = text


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


LOCK_FILE = ".lock"
_held_locks: dict[pathlib.Path, Any] = {}  # folder -> its open lock file, held until the command ends


def make_folder(folder: pathlib.Path, flag: str = "--out") -> pathlib.Path:
    """Creates `folder` (and its parents); raises UsageError if it is a file or cannot be written."""
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{flag} {folder} is a file; give a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"{flag} {folder} cannot be created: {error.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {folder} is not writable")
    return folder


def lock_folder(folder: pathlib.Path, flag: str = "--out") -> None:
    """Makes this process `folder`'s only writer (a lock the kernel frees when it dies); UsageError if another is."""
    folder = make_folder(folder, flag)
    if folder in _held_locks:
        return
    handle = open(folder / LOCK_FILE, "a+")  # noqa: SIM115 - held open until release_locks
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        if error.errno not in (errno.EAGAIN, errno.EACCES):
            raise
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise UsageError(f"{flag} {folder} is being written by {holder}; wait for it or give another {flag}") from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"process {os.getpid()}")
    handle.flush()
    _held_locks[folder] = handle


def release_locks() -> None:
    """Releases every folder this process locked (`lock_folder`)."""
    while _held_locks:
        _held_locks.popitem()[1].close()


MARKER = ".quadsim-run.json"  # {"kind", "package", "version"}: a folder is a run only if this package marked it
_TRAINER_OUTPUTS = (
    *("config.json", "run.json", "metrics.json", "metrics*.md", "metrics*.csv", "checkpoint", "snapshots"),
    *("tensorboard", "training_log.csv", "training_curve.png", "attitude.gif", "step_response.png", "figure2.png"),
    "evaluation_*.json",  # a study's batteries of the run's checkpoints
)
_EVALUATION_OUTPUTS = ("comparison.md", "comparison.csv", "robust.md", "robust.csv", "figure2.png", "attitude_*.gif")
RUN_OUTPUTS = {  # per kind of run, the names (glob patterns) of what it writes: all that --overwrite removes
    "ppo": _TRAINER_OUTPUTS,
    "sac": _TRAINER_OUTPUTS,
    "apg": _TRAINER_OUTPUTS,
    "compare": _EVALUATION_OUTPUTS,
    "sb3": (
        *_EVALUATION_OUTPUTS,
        *("ppo.zip", "sac.zip", "td3.zip", "a2c.zip", "ddpg.zip", "training.json", "training_log.csv", "tensorboard"),
    ),
    "export": ("quadsim_policy.h", "quadsim_policy.c", "libquadsim_policy.so", "quadsim_policy.onnx", "export.json"),
    "study": (
        *("study.json", "study.md", "study.png", "scenarios.png", "evaluation_settings.json", "classical"),
        *("ppo", "sac", "apg", "scenarios"),
    ),
}


PACKAGE = "quadsim-jax"
TRAINERS = ("ppo", "sac", "apg")


def run_kind(folder: pathlib.Path) -> str | None:
    """The kind of run (`RUN_OUTPUTS`'s keys) this package marked `folder` as holding; None for any other folder."""
    try:
        marker = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    kind = marker.get("kind") if isinstance(marker, dict) else None
    return kind if kind in RUN_OUTPUTS and marker.get("package") == PACKAGE else None


def mark_run(folder: pathlib.Path, kind: str) -> None:
    """Marks `folder` as holding a run of `kind` written by this package (`run_kind` reads it)."""
    write_json(folder / MARKER, {"kind": kind, "package": PACKAGE, "version": importlib.metadata.version(PACKAGE)})


def run_outputs(folder: pathlib.Path, kind: str) -> list[pathlib.Path]:
    """What a run of `kind` wrote into `folder`: its outputs, temporary files and marker (not its lock)."""
    found = {folder / MARKER} if (folder / MARKER).exists() else set()
    for pattern in RUN_OUTPUTS[kind]:
        found.update(folder.glob(pattern))
    found.update(p for p in folder.iterdir() if files.is_temporary(p))
    return sorted(found)


def claim_run_folder(
    folder: pathlib.Path,
    kind: str,
    overwrite: bool = False,
    resume: bool = False,
    flag: str = "--out",
    can_overwrite: bool = True,  # whether the command has an --overwrite for the refusal to name
) -> pathlib.Path:
    """Locks and marks `folder` for `kind`: taken if empty, kept to resume, emptied to overwrite, else refused."""
    had_lock = (folder / LOCK_FILE).exists()
    lock_folder(folder, flag)
    contents = [p for p in folder.iterdir() if p.name != LOCK_FILE]
    owner = run_kind(folder)
    refusal = None
    if contents and owner is None:
        refusal = f"{flag} {folder} holds files that are not a run of this package (no {MARKER}); give a new or empty"
        refusal += " folder"
    elif contents and not (resume and owner == kind) and not overwrite:
        finished = (folder / "metrics.json").is_file() or (folder / "comparison.md").is_file()
        state = "a finished" if finished else "an unfinished"
        going_on = f", --resume {folder} continues an unfinished one" if owner == kind and owner in TRAINERS else ""
        instead = "--overwrite replaces it" if can_overwrite else f"give another {flag}"
        refusal = f"{flag} {folder} holds {state} {owner} run; {instead}{going_on}"
    if refusal is not None:
        if not had_lock:  # the folder is left as it was found
            (folder / LOCK_FILE).unlink()
        _held_locks.pop(folder).close()
        raise UsageError(refusal)
    if contents and not (resume and owner == kind):
        for path in run_outputs(folder, owner):
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
    if owner != kind or not contents:
        mark_run(folder, kind)
    return folder


def relative(path: str | pathlib.Path, folder: pathlib.Path) -> str:
    """`path` relative to `folder` where it lies inside it (a copied or moved folder keeps working), else as is."""
    path = pathlib.Path(path)
    try:
        return str(path.absolute().relative_to(folder.absolute()))
    except ValueError:
        return str(path)


def versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on."""
    return {name: importlib.metadata.version(name) for name in ("jax", "brax", "flax", "optax", "quadsim-jax")}


def write_json(path: pathlib.Path, value: Any, indent: int | None = 2) -> None:
    """`value` as strict JSON at `path`, written whole or not at all (`quadsim_jax.files`)."""
    files.write_text(path, json.dumps(jsonable(value), indent=indent))


RECOMPUTE = "delete it to recompute it"


def read_json(path: pathlib.Path, advice: str = RECOMPUTE) -> Any:
    """The JSON at `path`; UsageError naming the file, with `advice`, if it cannot be read or is not JSON."""
    try:
        return json.loads(pathlib.Path(path).read_text())
    except OSError as error:
        raise UsageError(f"{path} cannot be read: {error.strerror}") from None
    except (ValueError, UnicodeDecodeError) as error:
        raise UsageError(f"{path} is not readable JSON ({error}); {advice}") from None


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
