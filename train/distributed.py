"""Seeds over the processes of a `jax.distributed` run: the flags, each process's share, gathering on process 0."""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import os
import pickle
import socket
import time
from collections.abc import Iterator
from typing import Any

import jax
import numpy as np

from train.cli import RunFailed, UsageError

WAIT_S = 7 * 24 * 3600  # how long a process waits for another's results, and at exit for the others
STARTUP_TIMEOUT_S = 60  # default of --startup-timeout
POLL_S = 5  # how often process 0, waiting for a result, checks that its sender still runs
CHUNK_BYTES = 1 << 20  # one key-value entry at most: gRPC limits a message's size
PREFIX = "quadsim_jax/train"  # results travel through the coordination service's key-value store, under this key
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
    group.add_argument(
        "--startup-timeout",
        type=float,
        default=STARTUP_TIMEOUT_S,
        metavar="S",
        help="seconds the processes wait for each other to start before giving up, naming the missing ones",
    )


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
    if not os.environ.get("JAX_CPU_COLLECTIVES_IMPLEMENTATION"):  # no device collective crosses processes here
        jax.config.update("jax_cpu_collectives_implementation", None)
    if not os.environ.get("JAX_ENABLE_PREEMPTION_SERVICE"):  # it takes SIGTERM as a notice for sync points
        jax.config.update("jax_enable_preemption_service", False)  # no one here polls: SIGTERM would do nothing
    if not os.environ.get("JAX_ENABLE_RECOVERABILITY"):  # a dead peer must not abort the others
        jax.config.update("jax_enable_recoverability", True)
    timeout = args.startup_timeout
    if not 0 < timeout <= WAIT_S:
        raise UsageError(f"--startup-timeout must be in (0, {WAIT_S}] seconds; got {timeout}")
    address = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    if address and args.num_processes is not None and args.process_id is not None and args.num_processes > 1:
        rendezvous(address, args.num_processes, args.process_id, timeout)
    try:
        jax.distributed.initialize(
            **given, initialization_timeout=max(int(timeout), 1), shutdown_timeout_seconds=WAIT_S
        )
    except (TypeError, ValueError) as error:
        raise UsageError(f"jax.distributed: {error} (--coordinator, --num-processes, --process-id)") from None


def rendezvous(address: str, count: int, index: int, timeout: float) -> None:
    """Every process meets process 0 on `address` within `timeout` s; RunFailed naming the missing ones."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--coordinator must be HOST:PORT with a port in 1..65535; got {address!r}")
    deadline = time.monotonic() + timeout
    if index == 0:
        _meet_as_coordinator(address, int(port), count, deadline, timeout)
    else:
        _meet_as_peer(address, host.strip("[]"), int(port), count, index, deadline, timeout)


def _meet_as_coordinator(address: str, port: int, count: int, deadline: float, timeout: float) -> None:
    try:
        server = socket.create_server(("", port))
    except OSError as error:
        raise UsageError(f"--coordinator {address}: port {port} cannot be used here ({error.strerror})") from None
    peers: dict[int, socket.socket] = {}
    with server:
        while len(peers) < count - 1 and (left := deadline - time.monotonic()) > 0:
            server.settimeout(left)
            try:
                connection, _ = server.accept()
                connection.settimeout(max(deadline - time.monotonic(), 0.1))
                hello = connection.recv(64).decode(errors="replace").split()
            except OSError:
                continue
            if len(hello) == 3 and hello[0] == "quadsim" and hello[2] == str(count) and hello[1].isdigit():
                peers[int(hello[1])] = connection
            else:
                connection.close()
        reply = b"go\n" if len(peers) == count - 1 else b"fail\n"
        for connection in peers.values():
            with contextlib.suppress(OSError):
                connection.sendall(reply)
            connection.close()
    missing = sorted(set(range(1, count)) - set(peers))
    if missing:
        raise RunFailed(
            f"--coordinator {address}: process(es) {', '.join(map(str, missing))} of {count} did not start within "
            f"{timeout:g} s (--startup-timeout); start every process with its --process-id"
        )


def _meet_as_peer(address: str, host: str, port: int, count: int, index: int, deadline: float, timeout: float):
    while (left := deadline - time.monotonic()) > 0:
        try:
            with socket.create_connection((host, port), timeout=min(left, 2.0)) as connection:
                connection.sendall(f"quadsim {index} {count}\n".encode())
                connection.settimeout(max(deadline - time.monotonic(), 0.1))
                reply = connection.recv(16)
        except (TimeoutError, ConnectionRefusedError):
            time.sleep(0.2)
            continue
        except OSError as error:
            raise RunFailed(f"--coordinator {address} cannot be reached from process {index}: {error}") from None
        if reply.strip() == b"go":
            return
        raise RunFailed(
            f"--coordinator {address}: process 0 gave up waiting for the other processes (--startup-timeout)"
        )
    raise RunFailed(
        f"--coordinator {address}: process 0 did not answer process {index} within {timeout:g} s "
        "(--startup-timeout); is it started, and is the address process 0's?"
    )


@contextlib.contextmanager
def session(args: argparse.Namespace) -> Iterator[None]:
    """`initialize(args)`, then the command runs as a one-process program seeing this process's devices only."""
    global _process
    initialize(args)
    from jax._src import distributed

    state = distributed.global_state  # read without starting JAX's backend
    if state.client is None or (state.num_processes or 1) == 1:
        yield
        return
    # Each process trains its own seeds and process 0 alone saves: orbax and pmap must see one process.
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
        if state.process_id == 0:  # the service lives in process 0: it stays until the others have left
            _wait_for_peers_to_leave(state.client, state.num_processes, time.monotonic() + 60)
        jax.process_count, jax.process_index, jax.device_count, jax.devices, jax.pmap = saved
        _process = None


def _wait_for_peers_to_leave(client, count: int, deadline: float) -> None:
    """Waits until no other process is connected, or until `deadline`."""
    # recoverable mode skips JAX's own shutdown barrier
    while time.monotonic() < deadline and set(client.get_live_nodes(list(range(count)))) - {0}:
        time.sleep(0.1)


def _local_pmap(pmap, devices: list):
    """`pmap` whose default devices are `devices[:n]`, `n` the mapped axis' size, never another process's."""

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


def share_size(seeds: int) -> int:
    """How many of `seeds` seeds this process trains (without listing them)."""
    return len(range(seeds)[process_index() :: process_count()])


def describe(seeds: list[int]) -> str:
    """`''`, or `' (process I of P: seeds ...)'` in a multi-process run."""
    if process_count() == 1:
        return ""
    mine = ", ".join(map(str, share(seeds))) or "none"
    return f" (process {process_index()} of {process_count()}: seeds {mine})"


def gather(value: Any) -> list[Any] | None:
    """Every process's `value` in process order, on process 0; None on the others (every process calls it)."""
    key = f"{PREFIX}/gather/{next(_calls)}"  # every process calls gather and broadcast in the same order
    if process_count() == 1:
        return [value]
    client = _client()
    if not is_main():
        _put(client, f"{key}/{process_index()}", pickle.dumps(value))
        return None
    values = [value]
    for process in range(1, process_count()):
        values.append(pickle.loads(_take(client, f"{key}/{process}", process)))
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


def _has(client, key: str) -> bool:
    try:
        client.key_value_try_get_bytes(key)
        return True
    except Exception:  # noqa: BLE001 - jax raises its runtime error for a missing key
        return False


def _take(client, key: str, sender: int) -> bytes:
    """`_get` of `sender`'s value, then its entries deleted; RunFailed if the sender stops before sending it."""
    while True:
        try:
            client.blocking_key_value_get_bytes(f"{key}/chunks", POLL_S * 1000)
            break
        except Exception:  # noqa: BLE001 - jax raises its runtime error on a timeout
            if sender in client.get_live_nodes(list(range(process_count()))) or _has(client, f"{key}/chunks"):
                continue
            raise RunFailed(
                f"process {sender} of {process_count()} stopped before sending its results; the seeds every process "
                "finished are in its run folder's snapshots: start the same processes again with --resume <run "
                "folder> (a study: the same command) to go on from them"
            ) from None
    data = _get(client, key)
    client.key_value_delete(f"{key}/chunks")
    for i in range(-(-len(data) // CHUNK_BYTES) or 1):
        client.key_value_delete(f"{key}/{i}")
    return data
