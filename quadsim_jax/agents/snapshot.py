"""A training run's snapshot on disk: `driver.Snapshot` as one `.npz` file, written whole or not at all.

The file holds the training states' and best params' leaves (`s<i>`, `b<i>`) and a JSON `meta` entry: the
epochs done, best rewards and steps, the history and a `tag` (the run config, seeds and devices) that `load`
compares, so a snapshot resumes only the run that wrote it. No pickle: `load` reads arrays only.
"""

from __future__ import annotations

import json
import os
import pathlib
import zipfile
from typing import Any

import numpy as np

from quadsim_jax.agents.driver import Snapshot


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
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "wb") as file:
        np.savez(file, meta=np.asarray(json.dumps(meta)), **arrays)
    os.replace(temporary, path)


def load(path: str | pathlib.Path, tag: dict[str, Any]) -> Snapshot:
    """The snapshot at `path`; raises ValueError naming the file if it is unreadable or another run's (`tag`)."""
    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as stored:
            meta = json.loads(str(stored["meta"]))
            states = [stored[f"s{i}"] for i in range(sum(k.startswith("s") for k in stored.files))]
            best = [stored[f"b{i}"] for i in range(sum(k.startswith("b") for k in stored.files))]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path} is not a readable training snapshot ({error}); delete it to train afresh") from None
    if meta.get("tag") != json.loads(json.dumps(tag)):
        differ = sorted(k for k in {*tag, *meta.get("tag", {})} if meta.get("tag", {}).get(k) != tag.get(k))
        raise ValueError(f"{path} is the snapshot of another run (its {', '.join(differ)} differ)")
    return Snapshot(meta["epochs"], states, best, meta["best_reward"], meta["best_steps"], meta["history"])
