"""Every workaround of brax 0.14.2's internals, each beside the brax behaviour it works around.

Import this module before any `brax` module: it imports mujoco's MJX warp bridge once with the one line
lines it prints when the optional `warp` package is missing ("Failed to import warp: ...") filtered out;
any other output, and every warning, passes through.
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import io
import sys
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

_WARP_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_warp_bridge() -> None:
    """Imports `mujoco.mjx.warp`, which brax imports, dropping only its missing-warp notices."""
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured), contextlib.suppress(ImportError):
        importlib.import_module("mujoco.mjx.warp")
    kept = [line for line in captured.getvalue().splitlines() if not line.startswith(_WARP_NOTICES)]
    if kept:
        print("\n".join(kept), file=sys.stdout)


_import_warp_bridge()


def with_keyword_signature(factory: Callable[..., Any], base: Callable[..., Any], **extra: Any) -> None:
    """Gives `factory` the signature of `base` plus keyword-only `extra` parameters (name=default).

    brax's `checkpoint.network_config` records a factory's keyword arguments by reading its signature,
    so a wrapper taking `**kwargs` would record none of brax's own.
    """
    signature = inspect.signature(base)
    added = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=d) for name, d in extra.items()]
    factory.__signature__ = signature.replace(parameters=[*signature.parameters.values(), *added])


def drop_unset_kwargs(config: Any) -> Any:
    """Removes `None` entries from a brax network config's `network_factory_kwargs`, in place.

    brax saves unset kernel initialisers as `null` and cannot load them back.
    """
    for name, value in list(config.network_factory_kwargs.items()):
        if value is None:
            del config.network_factory_kwargs[name]
    return config


@contextlib.contextmanager
def trainer_compiles_once():
    """Within it, brax's SAC and APG trainers compile their training epoch and their evaluation once each.

    Under jax 0.9 a `pmap(axis_name="i")` returns arrays on a mesh axis "i", while the trainers' first epoch
    gets its state from `device_put_replicated` (a mesh axis of that function's own name) and its env state
    from a plain `jit` (one device): the second epoch misses jit's cache and compiles again. brax's
    `acting.Evaluator` feeds each evaluation's output state back in (donated), and its mesh annotation follows
    the params' through the first calls, compiling the whole evaluation episode again each time. Here every
    pmapped argument is put on its axis from the start, and the evaluator's inputs on one device.
    """
    from brax.training import acting

    pmap, evaluate = jax.pmap, acting.Evaluator.run_evaluation

    def stable_pmap(fun, axis_name=None, **kwargs):
        mapped = pmap(fun, axis_name=axis_name, **kwargs)
        if axis_name is None or kwargs.get("in_axes", 0) != 0 or kwargs.get("devices") is not None:
            return mapped

        def call(*args):
            devices = np.array(jax.local_devices()[: jax.tree.leaves(args)[0].shape[0]])
            axis = jax.sharding.NamedSharding(
                jax.sharding.Mesh(devices, (axis_name,)), jax.sharding.PartitionSpec(axis_name)
            )
            return mapped(*jax.device_put(args, axis))

        return call

    def run_evaluation(self, policy_params, *args, **kwargs):
        device = jax.tree.leaves(self._eval_state_to_donate)[0].devices().pop()
        self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, device)
        return evaluate(self, jax.device_put(policy_params, device), *args, **kwargs)

    jax.pmap, acting.Evaluator.run_evaluation = stable_pmap, run_evaluation
    try:
        yield
    finally:
        jax.pmap, acting.Evaluator.run_evaluation = pmap, evaluate
