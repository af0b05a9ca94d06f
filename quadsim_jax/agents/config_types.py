"""Config values read from JSON or set by callers, checked against their fields' annotated types: each value as
its field's type (an int where a float is due becomes a float, a list a tuple), or a ValueError naming
`section.field` and what it allows."""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import numbers
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from quadsim_jax.config import FIELD_RANGES, PARAM_DEFAULTS, PARAM_SHAPES, EnvConfig

SEED_LIMIT = 2**32  # seeds are drawn as jax.random.PRNGKey(seed): 32 bits


def check_types(kind: type, values: Mapping[str, Any], section: str) -> dict[str, Any]:
    """`values` of fields of the dataclass `kind`, each as its annotated type (an int as a float where a float is
    due, a list as a tuple); raises ValueError naming `section.field` and what it allows, or an unknown field."""
    check_field_names(kind, section, values)
    fields = {field.name: field for field in dataclasses.fields(kind)}
    hints = _type_hints(kind)
    return {
        name: _typed(f"{section}.{name}", hints[name], value, _choices(kind, fields[name]))
        for name, value in values.items()
    }


def check_env_params(params: Any) -> dict[str, Any]:
    """EnvParams overrides, each a float or, for a field of shape (n,), a float or a tuple of n floats; raises
    ValueError naming `env_params.<name>` for a value of another kind."""
    check_param_names(params)
    checked = {}
    for name, value in params.items():
        shape = PARAM_SHAPES.get(name, ())
        if _is_number(value):
            checked[name] = float(value)
        elif shape and isinstance(value, (list, tuple)) and len(value) == shape[0] and all(map(_is_number, value)):
            checked[name] = tuple(float(item) for item in value)
        else:
            lists = f", or a list of {shape[0]} numbers" if shape else ""
            raise ValueError(f"env_params.{name} must be a number (not a bool or a string){lists}; got {shown(value)}")
    return checked


def check_seeds(seeds: Any) -> list[int]:
    """`seeds` as a list of ints, if they are one or more distinct ints in [0, 2**32); raises ValueError naming
    `seeds` otherwise."""
    allowed = "one or more distinct ints in [0, 2**32), not bools (jax.random.PRNGKey(seed) keeps 32 bits)"
    listed = None
    if isinstance(seeds, Iterable) and not isinstance(seeds, (str, bytes, Mapping)):
        with contextlib.suppress(TypeError):  # a 0-d array has no items
            listed = list(seeds)
    if listed is None:
        raise ValueError(f"seeds must be {allowed}; got {shown(seeds)}")
    seeds = listed
    bad = [seed for seed in seeds if not _is_int(seed) or not 0 <= seed < SEED_LIMIT]
    if not seeds or bad:
        among = f", of which {shown(bad[0])} is not" if bad else ""
        raise ValueError(f"seeds must be {allowed}; got {shown(seeds)}{among}")
    repeated = sorted(seed for seed, count in collections.Counter(seeds).items() if count > 1)
    if repeated:
        raise ValueError(f"seeds must be {allowed}; got {shown(seeds)}, which repeats {repeated}")
    return [int(seed) for seed in seeds]


def _typed(where: str, hint: Any, value: Any, choices: tuple[str, ...] = ()) -> Any:
    """`value` as type `hint` (bool, int, float, str or a tuple of one of these), or ValueError naming `where`."""
    if typing.get_origin(hint) is tuple and typing.get_args(hint)[1:] == (...,):
        item = typing.get_args(hint)[0]
        allowed, items, fits = _KINDS[item]
        if not isinstance(value, (list, tuple)) or not all(map(fits, value)):
            raise ValueError(f"{where} must be a list of {items}, each {allowed}; got {shown(value)}")
        return tuple(item(entry) for entry in value)
    allowed, _, fits = _KINDS[hint]
    if choices:
        allowed = f"one of {', '.join(choices)}"
    if not fits(value) or (choices and value not in choices):
        raise ValueError(f"{where} must be {allowed}; got {shown(value)}")
    return hint(value)


@functools.cache
def _type_hints(kind: type) -> dict[str, Any]:
    return typing.get_type_hints(kind)


def _choices(kind: type, field: dataclasses.Field) -> tuple[str, ...]:
    return tuple(field.metadata.get("choices") or (FIELD_RANGES[field.name].choices if kind is EnvConfig else ()))


def _is_int(value: Any) -> bool:
    """An int (a bool is none) within float range, where the schedules' arithmetic takes it."""
    return isinstance(value, numbers.Integral) and _is_number(value)


def _is_number(value: Any) -> bool:
    """An int or a float (a bool is none); an int only within float range."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


_KINDS: dict[type, tuple[str, str, Callable[[Any], bool]]] = {  # what a field takes, a list's items, the check
    bool: ("true or false (a bool)", "bools", lambda value: isinstance(value, bool)),
    int: ("an int (not a bool or a float) of magnitude below 1.8e308", "ints", _is_int),
    float: ("a number (an int or a float, not a bool or a string) of magnitude below 1.8e308", "numbers", _is_number),
    str: ("a string", "strings", lambda value: isinstance(value, str)),
}


def shown(value: Any, limit: int = 80) -> str:
    """`value`'s repr, cut to `limit` characters, and its type."""
    try:
        text = repr(value)
    except ValueError:  # an int too long to print
        text = "an int of many digits"
    return f"{text if len(text) <= limit else text[: limit - 3] + '...'} ({type(value).__name__})"


def require_object(name: str, value: Any) -> None:
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a JSON object (its field names to values); got {shown(value)}")


def check_param_names(params: Any) -> None:
    require_object("env_params", params)
    unknown = sorted(set(params) - set(PARAM_DEFAULTS), key=str)
    if unknown:
        raise ValueError(f"env_params must name EnvParams fields ({', '.join(PARAM_DEFAULTS)}); got {unknown}")


def check_field_names(section: Any, name: str, values: Mapping[str, Any]) -> None:
    known = {f.name for f in dataclasses.fields(section)}
    unknown = sorted(set(values) - known, key=str)
    if unknown:
        raise ValueError(f"{name} has no field(s) {unknown}; its fields: {', '.join(sorted(known))}")
