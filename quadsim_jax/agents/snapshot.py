"""A training run's snapshot on disk: `types.Snapshot` as one `.npz` file, written whole or not at all.

The file holds the training states' and best params' leaves (`s<i>`, `b<i>`) and a JSON `meta` entry: the
epochs done, best rewards and steps, the history and a `tag` (the run config, seeds and devices) that `load`
compares, so a snapshot resumes only the run that wrote it, and a `digest` (SHA-256 of the meta entry and every
array), so an edited or damaged snapshot is refused. No pickle: `load` reads arrays only.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import zipfile
from typing import Any

import numpy as np

from quadsim_jax import files
from quadsim_jax.agents.types import Snapshot


def save(path: str | pathlib.Path, snapshot: Snapshot, tag: dict[str, Any]) -> None:
    """Writes `snapshot` with `tag` to `path`: to a temporary name beside it, then renamed over it."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "tag": tag,
        "epochs": snapshot.epochs,
        "best_reward": snapshot.best_reward,
        "best_steps": snapshot.best_steps,
        "history": snapshot.history,
    }
    arrays = {f"s{i}": np.asarray(x) for i, x in enumerate(snapshot.states)}
    arrays.update({f"b{i}": np.asarray(x) for i, x in enumerate(snapshot.best)})
    entries = {"meta": np.asarray(json.dumps(meta)), **arrays}
    with files.atomic_path(path) as temporary, open(temporary, "wb") as file:
        np.savez(file, digest=np.asarray(_digest(entries)), **entries)


def _digest(entries: dict[str, np.ndarray]) -> str:
    """SHA-256 over the entries' names, dtypes, shapes and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(entries):
        value = np.ascontiguousarray(entries[name])
        digest.update(f"{name}:{value.dtype.str}:{value.shape};".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def load(path: str | pathlib.Path, tag: dict[str, Any]) -> Snapshot:
    """The snapshot at `path`; raises ValueError naming the file if it is unreadable or another run's (`tag`)."""
    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as stored:
            entries = {name: stored[name] for name in stored.files}
        digest = str(entries.pop("digest", ""))
        meta = json.loads(str(entries["meta"]))
        states = [entries[f"s{i}"] for i in range(sum(k.startswith("s") for k in entries))]
        best = [entries[f"b{i}"] for i in range(sum(k.startswith("b") for k in entries))]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path} is not a readable training snapshot ({error}); delete it to train afresh") from None
    if digest != _digest(entries):
        raise ValueError(
            f"{path} does not match its checksum (edited, damaged or written by an older version); delete it to "
            "train afresh"
        )
    if meta.get("tag") != json.loads(json.dumps(tag)):
        differ = sorted(k for k in {*tag, *meta.get("tag", {})} if meta.get("tag", {}).get(k) != tag.get(k))
        raise ValueError(f"{path} is the snapshot of another run (its {', '.join(differ)} differ)")
    return Snapshot(meta["epochs"], states, best, meta["best_reward"], meta["best_steps"], meta["history"])
