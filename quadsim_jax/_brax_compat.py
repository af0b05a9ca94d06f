"""Every workaround of brax 0.14.2's internals, each beside the brax behaviour it works around.

Import this module before any `brax` module: it imports mujoco's MJX warp bridge once, with the lines
it prints when the optional `warp` package is missing ("Failed to import warp: ...") filtered out;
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
