"""Property-based fuzzing of the core env: random valid configurations, extreme allowed parameters and
special-valued actions against the env's documented invariants; random invalid configurations against the
field-naming errors.

The allowed ranges below restate the README's configuration table; they are the contract, not read from the
code. Configurations come from a few static settings (one compilation each); the `EnvParams` values, which are
traced, are drawn freely.
"""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadsim_jax
from quadsim_jax.adapters._batched import observation_bound

# A bounded, reproducible run by default; QUADSIM_FUZZ_EXAMPLES=N runs a longer, randomised campaign.
_CAMPAIGN = int(os.environ.get("QUADSIM_FUZZ_EXAMPLES", "0"))
FUZZ = settings(
    max_examples=_CAMPAIGN or 60,
    deadline=None,
    derandomize=not _CAMPAIGN,
    suppress_health_check=[HealthCheck.too_slow],
)

# The README's ranges of the EnvParams values (low, high); "zero": 0 is allowed too.
RANGES = {
    "inertia": (1e-6, 1e3),
    "mass": (1e-3, 1e4),
    "gravity": (1e-2, 1e3),
    "arm": (1e-3, 10.0),
    "thrust_coeff": (1e-12, 1e-1),
    "drag_coeff": (1e-14, 1e-1),
    "w_max": (1.0, 1e5),
    "soft_rate_limit": (1e-3, 1e4),
    "input_cap": (1e-6, 1.0),
    "actuator_tau": (1e-6, 1e3),  # or 0
    "process_noise_var": (0.0, 1e4),
    "measurement_noise_var": (0.0, 1e4),
    "q_coeffs": (1e-6, 1e6),  # or 0
    "r_coeffs": (1e-6, 1e6),  # or 0
}
MEAN_BOUND = 1e3  # |noise mean|
RATE_BOUND = 1e4  # |initial rate|
TORQUE_LIMITS = (1e-12, 1e12)  # input_cap * U_max, N m
SHAPES = {"inertia": 3, "soft_rate_limit": 3, "input_cap": 3, "r_coeffs": 3, "q_coeffs": 6}

# Static settings: each compiles once. Short episodes; every switch and mode is on in at least one of them.
CONFIGS = [
    dict(t_end=0.16),
    dict(
        nonlinear=False,
        stochastic=True,
        integrator="rk4",
        reference_mode="constant",
        motor_saturation=True,
        action_delay=1,
        sim_freq=100.0,
        t_end=0.1,
    ),
    dict(
        stochastic=True,
        integrator="euler",
        reset_mode="persistent",
        reference_mode="random_axis",
        random_initial_attitude=True,
        terminate_on_soft_limit=False,
        inertia_randomization=0.5,
        motor_randomization=0.2,
        t_end=0.12,
    ),
    dict(
        reference_mode="constant",
        motor_saturation=True,
        t_start=1.0,
        t_end=1.1,
        control_freq=100.0,
        sim_freq=300.0,
    ),
]
EXTRA_STEPS = 2  # steps beyond t_end: truncation must hold at exactly episode_steps and stay reported after


@jax.jit
def _rollout(env, key, actions):
    """The first state, a trajectory of `step` and one of `step_autoreset` (over the actions twice)."""

    def advance(state, action):
        state = env.step(state, action)
        return state, state

    def advance_autoreset(state, action):
        state, final_obs = env.step_autoreset(state, action)
        return state, (state, final_obs)

    start = env.reset(key)
    plain = jax.lax.scan(advance, start, actions)[1]
    auto = jax.lax.scan(advance_autoreset, start, jnp.concatenate([actions, actions]))[1]
    return start, plain, auto


def _log_uniform(low, high):
    return st.floats(math.log(low), math.log(high)).map(math.exp)


def _positive(name):
    low, high = RANGES[name]
    if low == 0:  # the noise variances
        scalar = st.one_of(st.sampled_from([0.0, high]), _log_uniform(1e-12, high))
    else:
        scalar = st.one_of(st.sampled_from([low, high]), _log_uniform(low, high))
    if name in ("actuator_tau", "q_coeffs", "r_coeffs"):
        scalar = st.one_of(st.just(0.0), scalar)
    size = SHAPES.get(name, 6 if "noise" in name else 0)
    if not size:
        return scalar
    return st.one_of(scalar, st.lists(scalar, min_size=size, max_size=size).map(tuple))


def _signed(bound):
    magnitude = st.one_of(st.sampled_from([0.0, bound]), _log_uniform(1e-12, bound))
    return st.tuples(magnitude, st.sampled_from([1.0, -1.0])).map(lambda p: p[0] * p[1])


finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
special_actions = st.sampled_from([np.nan, np.inf, -np.inf, 3.4e38, -3.4e38, 1e30, 1e-45, -1e-45, -0.0, 0.0, 1.0, -1.0])
action_entry = st.one_of(special_actions, st.floats(-2.0, 2.0, width=32))


@st.composite
def valid_params(draw):
    """EnvParams overrides within the README's ranges; None keeps a default. Cross-field rules are met by
    construction (motor set) or by drawing within them (rate references)."""
    p = {name: draw(st.one_of(st.none(), _positive(name))) for name in RANGES if name not in ("w_max",)}
    for name in ("process_noise_mean", "measurement_noise_mean"):
        p[name] = draw(st.one_of(st.none(), _signed(MEAN_BOUND), st.lists(_signed(MEAN_BOUND), min_size=6, max_size=6)))
    rates = draw(st.lists(_signed(RATE_BOUND), min_size=3, max_size=3))
    p["initial_state"] = draw(st.one_of(st.none(), st.lists(finite32, min_size=3, max_size=3)))
    if p["initial_state"] is not None:
        p["initial_state"] = tuple(v for pair in zip(p["initial_state"], rates) for v in pair)
    soft = np.broadcast_to(np.asarray(35.0 if p["soft_rate_limit"] is None else p["soft_rate_limit"]), 3)
    fractions = draw(
        st.lists(st.one_of(st.sampled_from([1.0, -1.0, 0.0]), st.floats(-1.0, 1.0)), min_size=3, max_size=3)
    )
    ref_angles = draw(st.lists(finite32, min_size=3, max_size=3))
    ref_rates = np.float32(soft) * np.float32(fractions)  # within +-soft in float32
    p["reference"] = tuple(v for pair in zip(ref_angles, ref_rates.tolist()) for v in pair)
    # Motor set: w_max above the hover speed (with a margin), torque limits within range, else the defaults.
    hover_margin = draw(_log_uniform(1.01, 1e3))
    motors = {k: p[k] for k in ("mass", "gravity", "thrust_coeff", "drag_coeff", "arm", "input_cap")}
    if not _motors_ok(motors, hover_margin):
        for k in ("mass", "gravity", "thrust_coeff", "drag_coeff", "arm"):
            p[k] = None
    p["w_max"] = _w_max(p, hover_margin)
    if p["w_max"] is None:
        p["input_cap"] = None
    if not np.any(_value(p, "q_coeffs")) and not np.any(_value(p, "r_coeffs")):
        p["r_coeffs"] = None  # the costs must not all vanish
    return p


DEFAULTS = quadsim_jax.config.PARAM_DEFAULTS
WEAKEST = 1 - 0.2  # the largest motor_randomization in CONFIGS


def _value(p, name):
    return np.asarray(DEFAULTS[name] if p[name] is None else p[name], np.float64)


def _hover(p, weakest=1.0):
    return math.sqrt(
        float(_value(p, "mass")) * float(_value(p, "gravity")) / (4 * float(_value(p, "thrust_coeff")) * weakest)
    )


def _w_max(p, margin):
    w = _hover(p, WEAKEST) * margin
    if w > 1e5 or w < 1.0:
        return None
    return w


def _torque_limits(p, w_max, weakest=1.0):
    b, k, arm = (float(_value(p, n)) * s for n, s in (("thrust_coeff", weakest), ("drag_coeff", weakest), ("arm", 1)))
    dw2 = w_max**2 - _hover(p, weakest) ** 2
    return np.broadcast_to(_value(p, "input_cap"), 3) * np.array([arm * b * dw2, arm * b * dw2, 2 * k * dw2])


def _motors_ok(p, margin):
    w_max = _w_max(p, margin)
    if w_max is None:
        return False
    limits = np.concatenate([_torque_limits(p, w_max), _torque_limits(p, w_max, WEAKEST)])
    low, high = TORQUE_LIMITS
    return bool(np.all((limits >= 10 * low) & (limits <= high / 10)))


@FUZZ
@given(
    config=st.sampled_from(range(len(CONFIGS))),
    params=valid_params(),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_invariants_hold_over_rollouts_of_valid_configurations(config, params, seed, data):
    cfg = CONFIGS[config]
    env = quadsim_jax.make(**cfg, **params)
    steps = env.config.episode_steps
    actions = data.draw(
        st.lists(
            st.lists(action_entry, min_size=3, max_size=3), min_size=steps + EXTRA_STEPS, max_size=steps + EXTRA_STEPS
        )
    )
    with np.errstate(over="ignore"):
        actions = jnp.asarray(np.asarray(actions, np.float32))
    start, traj, (auto, auto_final_obs) = jax.device_get(_rollout(env, jax.random.key(seed), actions))
    bound = observation_bound(env).astype(np.float32)  # as the Box spaces state it
    pi = np.float32(np.pi)

    # The first state: wrapped angles, finite and in-bound observation, nothing ended.
    assert np.all(np.isfinite(start.x)) and np.all((start.x[::2] >= -pi) & (start.x[::2] < pi)), start.x
    assert np.all(np.isfinite(start.obs)) and not start.terminated and not start.truncated

    terminated, truncated = np.asarray(traj.terminated), np.asarray(traj.truncated)
    finite_x = np.all(np.isfinite(traj.x), axis=1)
    assert np.all(finite_x | terminated), "a non-finite state must terminate"
    assert not np.any(terminated & truncated), "never both terminated and truncated"
    step_count = np.arange(1, steps + EXTRA_STEPS + 1)
    np.testing.assert_array_equal(traj.step, step_count)
    assert not np.any(truncated[step_count < steps]), "no truncation before t_end"
    np.testing.assert_array_equal(truncated[step_count >= steps], ~terminated[step_count >= steps])
    angles = traj.x[:, ::2]
    assert np.all(((angles >= -pi) & (angles < pi)) | ~np.isfinite(angles)), angles
    # Reported values are finite on every step, terminated or not (documented replacements).
    assert np.all(np.isfinite(traj.obs)) and np.all(np.isfinite(traj.reward)) and np.all(traj.reward <= 0)
    # Without soft-limit termination the rate bounds are infinite (explicit Euler grows |I w| by
    # sqrt(1 + (w h)^2) a substep); with it, a running step's rates lie within the soft limits.
    assert np.all(np.isinf(bound[1::2])) != env.config.terminate_on_soft_limit
    running = ~terminated
    assert np.all(np.abs(start.obs) <= bound)
    assert np.all(np.abs(traj.obs[running]) <= bound), (traj.obs[running], bound)
    # Torques: within +-u_limit. With motor saturation the torques are recomputed from rotor speeds squared: clipped
    # rotors can cross-couple into yaw (up to the rotor envelope 2 k w_max^2), and the round trip through
    # w^2 ~ w_max^2 costs a few float32 ulps of w_max^2 times d b (roll, pitch) or k (yaw).
    params = env.params if traj.params is None else traj.params  # None: the env's own, shared by every step
    u_limit = np.asarray(env.params.u_limit if traj.params is None else jax.vmap(lambda p: p.u_limit)(params))
    u_limit = u_limit.astype(np.float64)
    torque = np.abs(np.asarray(traj.torque, np.float64))
    u_limit = np.broadcast_to(u_limit, torque.shape)
    assert np.all(np.isfinite(torque))
    tol = 1 + 1e-5
    if env.config.motor_saturation:
        w2_max = np.asarray(params.w_max, np.float64) ** 2
        k = np.asarray(params.drag_coeff, np.float64)
        db = np.asarray(params.arm, np.float64) * np.asarray(params.thrust_coeff, np.float64)
        ulps = 16 * np.finfo(np.float32).eps * w2_max
        db, ulps = (np.broadcast_to(v, torque.shape[:1]) for v in (db, ulps))
        assert np.all(torque[:, :2] <= u_limit[:, :2] * tol + (db * ulps)[:, None]), (torque, u_limit)
        assert np.all(torque[:, 2] <= 2 * k * w2_max * tol + k * ulps), (torque, 2 * k * w2_max)
    else:
        assert np.all(torque <= u_limit * tol), (torque, u_limit)

    # Auto-reset: each ended step hands over a fresh, finite, wrapped first state; a step count that reaches
    # episode_steps ends the episode; the finished step's reward, flags and final observation stay finite.
    ended = auto.terminated | auto.truncated
    assert not np.any(auto.terminated & auto.truncated)
    assert np.all(np.isfinite(auto.x)) and np.all((auto.x[:, ::2] >= -pi) & (auto.x[:, ::2] < pi))
    assert np.all(np.isfinite(auto.obs)) and np.all(np.isfinite(auto_final_obs)) and np.all(np.isfinite(auto.reward))
    np.testing.assert_array_equal(auto.step[ended], 0)
    previous = np.concatenate([[0], auto.step[:-1]])
    np.testing.assert_array_equal(auto.truncated, (previous + 1 == steps) & ~auto.terminated)
    np.testing.assert_array_equal(auto.step[~ended], previous[~ended] + 1)
    assert np.all(np.abs(auto.obs) <= bound), (auto.obs, bound)


# --- invalid configurations -------------------------------------------------------------------------------------

BOOLS = ["nonlinear", "stochastic", "random_initial_attitude", "terminate_on_soft_limit", "motor_saturation"]
CHOICES = {
    "integrator": ("dopri5", "rk4", "euler"),
    "reset_mode": ("fresh", "persistent"),
    "reference_mode": ("random", "random_axis", "constant"),
}
SETTING_RANGES = {
    "sim_freq": (1e-3, 1e6),
    "control_freq": (1e-3, 1e6),
    "t_start": (-1e6, 1e6),
    "t_end": (-1e6, 1e6),
    "inertia_randomization": (0.0, 1.0),
    "motor_randomization": (0.0, 1.0),
}
PARAM_FIELDS = sorted(RANGES) + ["process_noise_mean", "measurement_noise_mean", "initial_state", "reference"]


def _out_of_range(name):
    if name in ("process_noise_mean", "measurement_noise_mean"):
        return _signed(1e30).filter(lambda v: abs(v) > 1.01 * MEAN_BOUND)
    if name in ("initial_state", "reference"):
        return _log_uniform(1.01 * RATE_BOUND, 1e30).map(lambda v: (0.0, v, 0.0, 0.0, 0.0, 0.0))
    low, high = RANGES[name]
    above = _log_uniform(high * 1.01, 1e30)
    below = (
        st.one_of(_log_uniform(1e-30, low * 0.99), st.floats(-1e30, -1e-30)) if low > 0 else st.floats(-1e30, -1e-30)
    )
    if name in ("actuator_tau", "q_coeffs", "r_coeffs"):
        below = _log_uniform(1e-37, low * 0.99)  # 0 itself is allowed
    return st.one_of(above, below)


@st.composite
def invalid_case(draw):
    """(field, value, expected error) with every other field valid."""
    kind = draw(st.sampled_from(["type", "non-finite", "range", "shape"]))
    if kind == "type":
        field = draw(st.sampled_from(BOOLS + list(CHOICES) + ["action_delay"] + list(SETTING_RANGES) + PARAM_FIELDS))
        if field in BOOLS:
            value = draw(st.sampled_from(["False", "no", 0, 1, 0.5, None]))
        elif field in CHOICES:
            value = draw(st.sampled_from([0, None, True, ["rk4"]]))
        elif field == "action_delay":
            value = draw(st.sampled_from([True, False, 2.0, "2", None]))
        elif field in SETTING_RANGES:
            value = draw(st.sampled_from(["1.0", None, True, [1.0]]))
        else:
            value = draw(st.sampled_from(["1.0", "heavy", True, [True] * 3, [1.0, "x", 1.0], 1j, b"1"]))
        return field, value, TypeError
    if kind == "non-finite":
        field = draw(st.sampled_from(list(SETTING_RANGES) + PARAM_FIELDS))
        value = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        if field in ("initial_state", "reference"):
            value = (0.0, 0.0, value, 0.0, 0.0, 0.0)  # an angle: any finite value is allowed, never a non-finite one
        return field, value, ValueError
    if kind == "range":
        field = draw(st.sampled_from(list(SETTING_RANGES) + PARAM_FIELDS + ["action_delay"] + list(CHOICES)))
        if field == "action_delay":
            value = draw(st.one_of(st.integers(-(10**6), -1), st.integers(1001, 10**6)))
        elif field in CHOICES:
            value = draw(st.text(min_size=1, max_size=8).filter(lambda s: s not in CHOICES[field]))
        elif field in SETTING_RANGES:
            low, high = SETTING_RANGES[field]
            value = draw(
                st.one_of(st.floats(high + 1, 1e30), st.floats(-1e30, low - 1) if low < 0 else st.floats(-1e30, -1e-30))
            )
            if field in ("inertia_randomization", "motor_randomization"):
                value = draw(st.one_of(st.floats(1.0, 1e30), st.floats(-1e30, -1e-30)))
        else:
            value = draw(_out_of_range(field))
        return field, value, ValueError
    field = draw(st.sampled_from(PARAM_FIELDS))
    size = SHAPES.get(field, 6 if field in ("initial_state", "reference") or "noise" in field else 0)
    bad_sizes = [n for n in (1, 2, 3, 4, 5, 6, 7) if n != size]
    n = draw(st.sampled_from(bad_sizes))
    value = draw(st.sampled_from([[0.01] * n, [[0.01] * max(size, 1)]]))
    return field, value, ValueError


@FUZZ
@given(case=invalid_case())
def test_invalid_configurations_raise_errors_naming_the_field(case):
    field, value, error = case
    with pytest.raises(error) as info:
        quadsim_jax.make(**{field: value})
    message = str(info.value)
    assert field in message and repr(value) in message, message
