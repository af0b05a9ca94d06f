"""What every `EnvConfig` and `EnvParams` field accepts: the choices, the parameters' defaults and shapes, the one
table of ranges (`FIELD_RANGES`, rendered by `ranges_markdown()`) and each field's own check."""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsim_jax.validation import (
    FieldRange,
    as_float64,
    check_values,
    format_number,
    is_real_array_like,
    is_real_scalar,
    markdown_table,
    require,
)

RESET_MODES = ("fresh", "persistent")
REFERENCE_MODES = ("random", "random_axis", "constant")
INTEGRATORS = ("dopri5", "rk4", "euler")
OBSERVATION_SCALES = ("none", "limits")

MAX_SUBSTEPS = 10_000  # sim_freq / control_freq at most
MAX_EPISODE_STEPS = 10_000_000  # keeps the step count exact in float32 (< 2**24) and in int32
TORQUE_LIMIT_RANGE = (1e-12, 1e12)  # N m, input_cap * U_max: keeps R = r_c / U_limit^2 finite and normal


FIELD_RANGES: dict[str, FieldRange] = {
    # EnvConfig
    "nonlinear": FieldRange("bool"),
    "stochastic": FieldRange("bool"),
    "sim_freq": FieldRange(
        "real", 1e-3, 1e6, unit="Hz", rule=f"a whole multiple (1 to {format_number(MAX_SUBSTEPS)}) of control_freq"
    ),
    "control_freq": FieldRange("real", 1e-3, 1e6, unit="Hz"),
    "t_start": FieldRange("real", -1e6, 1e6, unit="s"),
    "t_end": FieldRange(
        "real",
        -1e6,
        1e6,
        unit="s",
        rule="> t_start, and (t_end - t_start) * control_freq a whole number in "
        f"[1, {format_number(MAX_EPISODE_STEPS)}]",
    ),
    "integrator": FieldRange("choice", choices=INTEGRATORS),
    "reset_mode": FieldRange("choice", choices=RESET_MODES),
    "reference_mode": FieldRange("choice", choices=REFERENCE_MODES),
    "random_initial_attitude": FieldRange("bool"),
    "terminate_on_soft_limit": FieldRange("bool"),
    "observation_scale": FieldRange("choice", choices=OBSERVATION_SCALES),
    "motor_saturation": FieldRange("bool"),
    "action_delay": FieldRange("int", 0, 1000, unit="control steps"),
    "inertia_randomization": FieldRange("real", 0.0, 1.0, high_open=True),
    "motor_randomization": FieldRange(
        "real",
        0.0,
        1.0,
        high_open=True,
        rule="with b, k scaled by (1 - r): w_max above the hover speed, torque limits in range",
    ),
    # EnvParams
    "inertia": FieldRange("array", 1e-6, 1e3, unit="kg m^2"),
    "mass": FieldRange("array", 1e-3, 1e4, unit="kg"),
    "gravity": FieldRange("array", 1e-2, 1e3, unit="m/s^2"),
    "arm": FieldRange("array", 1e-3, 10.0, unit="m"),
    "thrust_coeff": FieldRange("array", 1e-12, 1e-1, unit="N s^2"),
    "drag_coeff": FieldRange("array", 1e-14, 1e-1, unit="N m s^2"),
    "w_max": FieldRange("array", 1.0, 1e5, unit="rad/s", rule="> the hover speed sqrt(m g / 4 b)"),
    "soft_rate_limit": FieldRange("array", 1e-3, 1e4, unit="rad/s"),
    "input_cap": FieldRange(
        "array",
        1e-6,
        1.0,
        rule="torque limits input_cap * U_max in "
        f"[{format_number(TORQUE_LIMIT_RANGE[0])}, {format_number(TORQUE_LIMIT_RANGE[1])}] N m",
    ),
    "actuator_tau": FieldRange("array", 1e-6, 1e3, zero=True, unit="s (0: off)"),
    "process_noise_mean": FieldRange("array", -1e3, 1e3, unit="rad/s (angles), rad/s^2 (rates)"),
    "process_noise_var": FieldRange("array", 0.0, 1e4, unit="(rad/s)^2, (rad/s^2)^2"),
    "measurement_noise_mean": FieldRange("array", -1e3, 1e3, unit="rad, rad/s"),
    "measurement_noise_var": FieldRange("array", 0.0, 1e4, unit="rad^2, (rad/s)^2"),
    "q_coeffs": FieldRange("array", 1e-6, 1e6, zero=True, rule="q_coeffs and r_coeffs not all 0"),
    "r_coeffs": FieldRange("array", 1e-6, 1e6, zero=True),
    "initial_state": FieldRange("array", -1e4, 1e4, free_angles=True, unit="rad/s"),
    "reference": FieldRange("array", -1e4, 1e4, free_angles=True, unit="rad/s", rule="rates within +-soft_rate_limit"),
}


def ranges_markdown() -> str:
    """`FIELD_RANGES` as a markdown table (field, type, allowed, condition across fields)."""
    return markdown_table(FIELD_RANGES, PARAM_SHAPES)


PARAM_DEFAULTS: dict[str, Any] = {
    "inertia": (0.0213, 0.02217, 0.0282),
    "mass": 1.587,
    "gravity": 9.81,
    "arm": 0.243,
    "thrust_coeff": 3.7102e-5,
    "drag_coeff": 7.6933e-7,
    "w_max": 494.27,
    "soft_rate_limit": (35.0, 35.0, 35.0),
    "input_cap": (1.0, 1.0, 1.0),
    "actuator_tau": 0.0,
    "process_noise_mean": 0.0,
    "process_noise_var": 0.01,
    "measurement_noise_mean": 0.0,
    "measurement_noise_var": 0.01,
    "q_coeffs": (200.0, 1.0, 200.0, 1.0, 200.0, 1.0),
    "r_coeffs": (10.0, 10.0, 10.0),
    "initial_state": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "reference": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
}

PARAM_SHAPES: dict[str, tuple[int, ...]] = {  # one env's shape of each EnvParams field that is no scalar
    "inertia": (3,),
    "soft_rate_limit": (3,),
    "input_cap": (3,),
    "process_noise_mean": (6,),
    "process_noise_var": (6,),
    "measurement_noise_mean": (6,),
    "measurement_noise_var": (6,),
    "q_coeffs": (6,),
    "r_coeffs": (3,),
    "initial_state": (6,),
    "reference": (6,),
}


def check_setting(name: str, value: Any, dtype: np.dtype) -> Any:
    """`value` of the `EnvConfig` field `name` checked for type and range, as a Python bool, int, float or str."""
    spec = FIELD_RANGES[name]
    if spec.kind == "bool":
        require(isinstance(value, (bool, np.bool_)), name, "a bool (True or False)", value, TypeError)
        return bool(value)
    if spec.kind == "choice":
        require(isinstance(value, str), name, f"a string, one of {spec.choices}", value, TypeError)
        require(value in spec.choices, name, spec.allowed(), value)
        return str(value)
    if spec.kind == "int":
        require(
            isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)),
            name,
            "an integer (a Python or numpy int, not a bool)",
            value,
            TypeError,
        )
        check_values(name, spec, as_float64(name, value), value, dtype)
        return int(value)
    require(is_real_scalar(value), name, "a real number (int or float, not a bool or a string)", value, TypeError)
    check_values(name, spec, as_float64(name, value), value, dtype)
    return float(value)


def check_param(name: str, value: Any, dtype: np.dtype) -> np.ndarray:
    """`value` checked for type, shape and range, as an array in `dtype`."""
    spec, shape = FIELD_RANGES[name], PARAM_SHAPES.get(name, ())
    what = f"a real number or an array-like of real numbers of shape {shape}" if shape else "a real number"
    require(is_real_array_like(value), name, f"{what} (not a bool, a string or None)", value, TypeError)
    array = as_float64(name, value)
    if array.shape != shape:
        require(
            array.ndim == 0 and bool(shape),
            name,
            f"of shape {shape} (or a scalar to broadcast); its shape is {array.shape}",
            value,
        )
        array = np.full(shape, array)
    return check_values(name, spec, array, value, dtype)
