"""Seeds over the processes of a `jax.distributed` run: the flags, each process's share, gathering on process 0.

`--coordinator HOST:PORT --num-processes P --process-id I` (or JAX's own `JAX_COORDINATOR_ADDRESS`, with the
process count and id from the flags or from a cluster JAX detects, e.g. SLURM or Open MPI) start the run; with
neither, nothing is initialised and the command runs as one process. Process I trains `seeds[I::P]` (vmapped in one
program over that process's local devices, whatever the trainer); every process's
results then travel to process 0, which alone writes the outputs (run folders, study.json); the others write
nothing. Inside the run each process is, to every library, a program of its own (`session`).

The results travel through the key-value store of JAX's coordination service (the service that
`jax.distributed.initialize` starts on process 0), not through device collectives nor a shared folder: it needs
no shared file system, no device program common to the processes (whose seeds and evaluations differ), carries
any picklable result (no padding to a common shape) and waits as long as asked (`WAIT_S`). No device collective
crosses processes, so on CPU the cross-process collectives (gloo by default) are switched off before
initialising: with gloo on, XLA:CPU routes even the in-process gradient averages of PPO's and APG's devices through it
(30 times slower per all-reduce, measured here).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import os
import pickle
from collections.abc import Iterator
from typing import Any

import jax
import numpy as np

from train.cli import UsageError

WAIT_S = 7 * 24 * 3600  # how long a process waits for another's results, and at exit for the others
CHUNK_BYTES = 1 << 20  # one key-value entry at most: gRPC limits a message's size
PREFIX = "quadsim_jax/train"
_calls = itertools.count()
_process: tuple[int, int] | None = None  # (index, count) of this process while a multi-process session runs


def add_flags(parser: argparse.ArgumentParser) -> None:
    """`--coordinator`, `--num-processes` and `--process-id`, in a group of their own."""
    group = parser.add_argument_group(
        "multi-process (jax.distributed)",
        "Seeds split over processes (on one machine or many): process I trains seeds[I::P], process 0 gathers "
        "the results and alone writes the outputs. Start the same command once per process, each with its "
        "--process-id. Without these flags, JAX's JAX_COORDINATOR_ADDRESS (with a cluster JAX detects for the "
        "count and id) starts it; with neither, one process.",
    )
    group.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address (a free port)")
    group.add_argument("--num-processes", type=int, default=None, metavar="P", help="processes in the run")
    group.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0 to P - 1")


def initialize(args: argparse.Namespace) -> None:
    """`jax.distributed.initialize` from the flags or JAX's environment, before JAX starts; else nothing."""
    given = {
        "coordinator_address": args.coordinator,
        "num_processes": args.num_processes,
        "process_id": args.process_id,
    }
    if all(v is None for v in given.values()) and not os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return
    from jax._src import distributed

    if distributed.global_state.client is not None:  # already initialised (a caller's own program)
        return
    if args.num_processes is not None and args.num_processes < 1:
        raise UsageError(f"--num-processes must be at least 1; got {args.num_processes}")
    if args.process_id is not None and not 0 <= args.process_id < (args.num_processes or args.process_id + 1):
        raise UsageError(f"--process-id must be 0 to --num-processes - 1; got {args.process_id}")
    if not os.environ.get("JAX_CPU_COLLECTIVES_IMPLEMENTATION"):
        jax.config.update("jax_cpu_collectives_implementation", None)
    if not os.environ.get("JAX_ENABLE_PREEMPTION_SERVICE"):  # it takes SIGTERM as a notice for sync points
        jax.config.update("jax_enable_preemption_service", False)  # no one here polls: SIGTERM would do nothing
    try:
        jax.distributed.initialize(**given, shutdown_timeout_seconds=WAIT_S)
    except (TypeError, ValueError) as error:
        raise UsageError(f"jax.distributed: {error} (--coordinator, --num-processes, --process-id)") from None


@contextlib.contextmanager
def session(args: argparse.Namespace) -> Iterator[None]:
    """`initialize(args)`, then, in a multi-process run, the command runs with `jax.process_count()` 1,
    `jax.process_index()` 0, `jax.devices()` this process's devices and `jax.pmap` over them by default.

    orbax reads these to make every process take part in each checkpoint's save and load, and a `pmap` given
    no devices would span every process's. Here each process trains seeds of its own and process 0 alone saves
    and loads, so they must see one process, as when it runs alone (a seed then trains as in a one-process run);
    only this module's functions (`process_index`, `gather`, ...) know the others.
    """
    global _process
    initialize(args)
    from jax._src import distributed

    state = distributed.global_state  # read without starting JAX's backend
    if state.client is None or (state.num_processes or 1) == 1:
        yield
        return
    saved = jax.process_count, jax.process_index, jax.device_count, jax.devices, jax.pmap
    _process = state.process_id, state.num_processes
    local_devices = jax.local_devices
    jax.process_count = lambda backend=None: 1
    jax.process_index = lambda backend=None: 0
    jax.device_count = jax.local_device_count
    jax.devices = lambda backend=None: local_devices(backend=backend)
    jax.pmap = _local_pmap(jax.pmap, local_devices())
    try:
        yield
    finally:
        jax.process_count, jax.process_index, jax.device_count, jax.devices, jax.pmap = saved
        _process = None


def _local_pmap(pmap, devices: list):
    """`pmap` whose default devices are `devices[:n]`, `n` the mapped axis' size (the first argument's leading
    axis; all of `devices` where the first argument is not mapped): without devices, `jax.pmap` in a
    multi-process run maps over every process's devices as one computation."""

    def local_pmap(fun, *args, **kwargs):
        if kwargs.get("devices") is not None:
            return pmap(fun, *args, **kwargs)
        kwargs.pop("devices", None)
        mapped = kwargs.get("in_axes", 0)
        compiled: dict[int, Any] = {}

        @functools.wraps(fun)
        def call(*call_args, **call_kwargs):
            first = jax.tree.leaves(call_args[:1])
            n = first[0].shape[0] if mapped == 0 and first and np.ndim(first[0]) else len(devices)
            if n not in compiled:
                compiled[n] = pmap(fun, *args, devices=devices[:n], **kwargs)
            return compiled[n](*call_args, **call_kwargs)

        return call

    return local_pmap


def process_index() -> int:
    """This process's index in the run (0 where it runs alone)."""
    return _process[0] if _process else jax.process_index()


def process_count() -> int:
    """Processes in the run (1 where it runs alone)."""
    return _process[1] if _process else jax.process_count()


def is_main() -> bool:
    """Whether this process writes the outputs (process 0, or the only one)."""
    return process_index() == 0


def share(seeds: list[int]) -> list[int]:
    """This process's seeds: `seeds[process_index::process_count]`."""
    return seeds[process_index() :: process_count()]


def describe(seeds: list[int]) -> str:
    """`''`, or `' (process I of P: seeds ...)'` in a multi-process run."""
    if process_count() == 1:
        return ""
    mine = ", ".join(map(str, share(seeds))) or "none"
    return f" (process {process_index()} of {process_count()}: seeds {mine})"


def gather(value: Any) -> list[Any] | None:
    """Every process's `value` in process order, on process 0; None on the others.

    Every process must call `gather` and `broadcast` in the same order (each call has its own keys).
    """
    key = f"{PREFIX}/gather/{next(_calls)}"
    if process_count() == 1:
        return [value]
    client = _client()
    if not is_main():
        _put(client, f"{key}/{process_index()}", pickle.dumps(value))
        return None
    values = [value]
    for process in range(1, process_count()):
        values.append(pickle.loads(_take(client, f"{key}/{process}")))
    return values


def broadcast(value: Any) -> Any:
    """Process 0's `value`, on every process."""
    key = f"{PREFIX}/broadcast/{next(_calls)}"
    if process_count() == 1:
        return value
    client = _client()
    if is_main():
        _put(client, key, pickle.dumps(value))
        return value
    return pickle.loads(_get(client, key))


def _client():
    from jax._src import distributed

    return distributed.global_state.client


def _put(client, key: str, data: bytes) -> None:
    chunks = [data[i : i + CHUNK_BYTES] for i in range(0, len(data), CHUNK_BYTES)] or [b""]
    for i, chunk in enumerate(chunks):
        client.key_value_set_bytes(f"{key}/{i}", chunk)
    client.key_value_set_bytes(f"{key}/chunks", str(len(chunks)).encode())  # last: the reader waits for it


def _get(client, key: str) -> bytes:
    count = int(client.blocking_key_value_get_bytes(f"{key}/chunks", WAIT_S * 1000).decode())
    return b"".join(client.blocking_key_value_get_bytes(f"{key}/{i}", WAIT_S * 1000) for i in range(count))


def _take(client, key: str) -> bytes:
    """`_get`, then the entries are deleted (only process 0 reads a gathered value)."""
    data = _get(client, key)
    client.key_value_delete(f"{key}/chunks")
    for i in range(-(-len(data) // CHUNK_BYTES) or 1):
        client.key_value_delete(f"{key}/{i}")
    return data
