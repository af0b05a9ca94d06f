"""What a setting may be, in data (`FieldRange`), and the checks that enforce it after the dtype conversion.

`quadsim_jax.field_ranges.FIELD_RANGES` holds one `FieldRange` per `EnvConfig` and `EnvParams` field. Values are
checked after their conversion to the working dtype (float32, or float64 under `jax_enable_x64`), so a value
that overflows to inf or underflows to 0 there is refused. A bad value raises TypeError (wrong type) or
ValueError (wrong shape, non-finite, out of range), naming the field, the value given and what is allowed.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any

import jax.numpy as jnp
import numpy as np

ANGLE_INDEX = (0, 2, 4)  # the state's angle entries
RATE_INDEX = (1, 3, 5)  # the state's rate entries


def format_number(value: float) -> str:
    """`value` as a short literal: an integer below 1000, else mantissa e exponent."""
    if value == int(value) and abs(value) < 1e3:
        return str(int(value))
    mantissa, exponent = f"{value:e}".split("e")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{int(exponent)}"


@dataclasses.dataclass(frozen=True)
class FieldRange:
    """What one `EnvConfig` or `EnvParams` field accepts.

    kind: "bool" (a bool or numpy bool), "int" (a Python or numpy integer, not a bool), "real" (a Python or
    numpy real number, not a bool or a string), "choice" (one of `choices`), "array" (a real number or an
    array-like of real numbers of the field's shape; a scalar broadcasts over a (3,) or (6,) field).
    Numbers lie in [low, high] (high excluded when `high_open`), or are exactly 0 when `zero`; with
    `free_angles` the angle entries (0, 2, 4) may be any finite value (they are wrapped to [-pi, pi)) and the
    bounds apply to the rates. `rule` states a condition across fields, checked too.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    high_open: bool = False
    zero: bool = False
    free_angles: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    rule: str = ""

    def allowed(self) -> str:
        """The allowed values in words."""
        if self.kind == "bool":
            return "a bool"
        if self.kind == "choice":
            return f"one of {self.choices}"
        interval = f"[{format_number(self.low)}, {format_number(self.high)}{')' if self.high_open else ']'}"
        text = f"0 or in {interval}" if self.zero else f"in {interval}"
        if self.free_angles:
            text = f"any finite angles (entries 0, 2, 4; wrapped to [-pi, pi)) and rates {text}"
        if self.kind == "int":
            text = f"an integer {text}"
        return f"{text} {self.unit}".rstrip()


def working_dtype() -> np.dtype:
    """The float dtype parameters are stored in: float32, or float64 under `jax_enable_x64`."""
    return np.dtype(jnp.result_type(float))


def check_values(name: str, spec: FieldRange, array: np.ndarray, given: Any, dtype: np.dtype) -> np.ndarray:
    """Checks finiteness and range of `array` after its conversion to `dtype`; returns the converted array."""
    with np.errstate(over="ignore", under="ignore"):
        converted = array.astype(dtype)

    def in_range(values):
        values = values.reshape(-1)
        if spec.free_angles:
            values = values[np.array(RATE_INDEX)]
        low, high = dtype.type(spec.low), dtype.type(spec.high)
        ok = (values >= low) & ((values < high) if spec.high_open else (values <= high))
        return bool(np.all(ok | (values == 0))) if spec.zero else bool(np.all(ok))

    with np.errstate(invalid="ignore"):
        changed = bool(
            np.any(np.isfinite(array) & ~np.isfinite(converted)) or np.any((array != 0) & (converted == 0))
        ) or in_range(array.astype(np.float64)) != in_range(converted)
    note = f" ({converted.tolist()} in {dtype.name})" if changed else ""
    finite = f"finite in {dtype.name} (magnitude at most {float(np.finfo(dtype).max):.4g})"
    require(bool(np.all(np.isfinite(converted))), name, finite, given, note=note)
    require(in_range(converted), name, spec.allowed(), given, note=note)
    return converted


def is_real_scalar(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_real_array_like(value: Any) -> bool:
    if value is None or isinstance(value, (str, bytes, bool, np.bool_)):
        return False
    if isinstance(value, (list, tuple)):
        return all(is_real_array_like(item) for item in value)
    if isinstance(value, numbers.Real):
        return True
    try:
        kind = np.asarray(value).dtype.kind
    except Exception:  # noqa: BLE001 - anything numpy cannot read is not an array of numbers
        return False
    return kind in "iuf"


def as_float64(name: str, value: Any) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except OverflowError:  # a Python int beyond float64
        require(False, name, "finite (an integer this large overflows float64)", value)
    except ValueError:  # ragged nesting
        require(False, name, "a real number or a rectangular array-like of real numbers", value)
    raise AssertionError("unreachable")


def require(
    condition: bool, field: str, allowed: str, value: Any, error: type[Exception] = ValueError, note: str = ""
) -> None:
    if not condition:
        shown = f"{value!r} ({type(value).__name__})" if error is TypeError else repr(value)
        raise error(f"{field} must be {allowed}; got {shown}{note}")


def markdown_table(table: dict[str, FieldRange], shapes: dict[str, tuple[int, ...]]) -> str:
    """A markdown table of `table` (field, type, allowed, condition across fields); `shapes` of array fields."""
    kinds = {"bool": "bool", "int": "int", "real": "number", "choice": "str", "array": "number"}
    rows = ["| field | type | allowed (after conversion to float32/float64) | also |", "|---|---|---|---|"]
    for name, spec in table.items():
        shape = shapes.get(name, ())
        kind = f"{shape} array or a scalar (broadcast)" if shape else kinds[spec.kind]
        rows.append(f"| `{name}` | {kind} | {spec.allowed()} | {spec.rule} |")
    return "\n".join(rows) + "\n"
