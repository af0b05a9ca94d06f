"""Files written whole or not at all: built under a temporary name beside the target, then renamed over it.

A process killed while writing, or a write that fails (a full disk), leaves the old file or none, never part of
one: `atomic_path` removes its temporary file when the write raises.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
from collections.abc import Iterator

TEMPORARY_SUFFIX = ".tmp"


def temporary_name(path: str | os.PathLike) -> pathlib.Path:
    """The hidden name beside `path` that this process writes it under: `.<name>.<pid>.tmp`."""
    path = pathlib.Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}{TEMPORARY_SUFFIX}")


def is_temporary(path: str | os.PathLike) -> bool:
    """Whether `path` is a name `temporary_name` makes: a write not (or never) finished."""
    name = pathlib.Path(path).name
    return name.startswith(".") and name.endswith(TEMPORARY_SUFFIX)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
    """Yields the temporary path to write `path`'s content to; renames it over `path` when the block ends, or
    removes it if the block raises. Folders above `path` are created."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = temporary_name(path)
    try:
        yield temporary
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """`text` at `path`, written whole or not at all."""
    with atomic_path(path) as temporary:
        temporary.write_text(text)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """`data` at `path`, written whole or not at all."""
    with atomic_path(path) as temporary:
        temporary.write_bytes(data)
