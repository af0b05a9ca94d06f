"""Hostile input: configuration validation, float32/float64 boundaries, angle wrapping, action shapes
and non-finite steps.

The expectations are the documented contract (README configuration tables, QuadSimEnv docstring): a bad value
raises TypeError (wrong type) or ValueError (shape, non-finite, range) naming the field and the value given;
values are judged after their conversion to the working dtype.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import quadsim_jax
from quadsim_jax import dynamics
from quadsim_jax.config import EnvConfig, make_params

NAN, INF = float("nan"), float("inf")


def _raises(error, field, value, **kwargs):
    with pytest.raises(error) as info:
        quadsim_jax.make(**kwargs)
    message = str(info.value)
    assert field in message, message
    assert repr(value) in message, message
    return message


TYPE_ERRORS = [
    ("nonlinear", "False"),
    ("stochastic", "no"),
    ("random_initial_attitude", 0.5),
    ("terminate_on_soft_limit", 1),
    ("motor_saturation", None),
    ("action_delay", True),
    ("action_delay", 2.0),
    ("action_delay", "2"),
    ("sim_freq", "250"),
    ("t_end", None),
    ("inertia_randomization", True),
    ("integrator", 1),
    ("reset_mode", None),
    ("mass", "1.5"),
    ("mass", "heavy"),
    ("mass", True),
    ("initial_state", "000000"),
    ("inertia", [0.02, "0.02", 0.03]),
    ("inertia", [0.02, None, 0.03]),
    ("input_cap", [True, 1.0, 1.0]),
    ("reference", b"\x00" * 6),
    ("q_coeffs", {"phi": 200.0}),
    ("r_coeffs", 10 + 0j),
]


@pytest.mark.parametrize("field, value", TYPE_ERRORS, ids=[f"{f}={v!r}" for f, v in TYPE_ERRORS])
def test_wrong_types_are_type_errors_naming_field_and_value(field, value):
    _raises(TypeError, field, value, **{field: value})


VALUE_ERRORS = [
    # non-finite, for settings and parameters (never an OverflowError)
    ("sim_freq", INF),
    ("t_end", INF),
    ("t_start", NAN),
    ("control_freq", NAN),
    ("inertia_randomization", NAN),
    ("mass", NAN),
    ("inertia", (NAN, 0.02, 0.03)),
    ("initial_state", (0.0, INF, 0.0, 0.0, 0.0, 0.0)),
    ("reference", (-INF, 0.0, 0.0, 0.0, 0.0, 0.0)),
    ("mass", 10**400),
    # beyond float32 in either direction
    ("inertia", (1e39, 0.02, 0.03)),
    ("inertia", (1e-46, 0.02, 0.03)),
    ("mass", 1e-50),
    ("thrust_coeff", 1e-40),
    # ranges that keep the dynamics, the reward and the observation finite
    ("input_cap", 1e-30),
    ("input_cap", 1.5),
    ("soft_rate_limit", 1e-30),
    ("soft_rate_limit", 1e30),
    ("q_coeffs", 1e38),
    ("q_coeffs", 1e-30),
    ("r_coeffs", -1.0),
    ("r_coeffs", 1e7),
    ("reference", (0.0, 40.0, 0.0, 0.0, 0.0, 0.0)),  # a rate reference beyond the 35 rad/s soft limit
    ("initial_state", (0.0, 1e5, 0.0, 0.0, 0.0, 0.0)),
    ("process_noise_var", 1e5),
    ("measurement_noise_var", -1e-3),
    ("process_noise_mean", 1e4),
    ("measurement_noise_mean", -1e4),
    ("actuator_tau", 1e-30),
    ("actuator_tau", -0.1),
    ("gravity", 0.0),
    ("arm", 100.0),
    ("drag_coeff", 1.0),
    ("w_max", 2e5),
    ("w_max", 300.0),  # below the hover speed 323.9 rad/s
    ("sim_freq", 1e7),
    ("control_freq", 1e-4),
    ("t_end", 1e6),  # 5e7 control steps
    ("t_start", -2e6),
    ("action_delay", 1001),
    ("action_delay", np.int64(-1)),
    ("inertia_randomization", -0.1),
    ("motor_randomization", 0.9),  # b (1 - r) cannot hover below w_max
    ("integrator", "rk45"),
    # shapes
    ("initial_state", [0.0] * 5),
    ("initial_state", [[0.0] * 6]),
    ("inertia", [0.02, 0.02]),
    ("mass", [1.5]),
]


@pytest.mark.parametrize("field, value", VALUE_ERRORS, ids=[f"{f}={v!r}"[:60] for f, v in VALUE_ERRORS])
def test_bad_values_are_value_errors_naming_field_and_value(field, value):
    _raises(ValueError, field, value, **{field: value})


def test_cost_coefficients_must_not_all_vanish():
    _raises(ValueError, "q_coeffs", 0.0, q_coeffs=0.0, r_coeffs=0.0)
    quadsim_jax.make(q_coeffs=0.0)  # the torque cost alone is a valid cost
    quadsim_jax.make(q_coeffs=(200.0, 0.0, 200.0, 0.0, 0.0, 0.0), r_coeffs=0.0)


def test_accepted_inputs_keep_working_and_are_canonical():
    config = EnvConfig(action_delay=np.int64(2), nonlinear=np.bool_(False), sim_freq=np.float32(250.0), t_end=5)
    assert config == EnvConfig(action_delay=2, nonlinear=False) and hash(config) == hash(
        EnvConfig(action_delay=2, nonlinear=False)
    )
    assert type(config.action_delay) is int and type(config.nonlinear) is bool and type(config.sim_freq) is float
    env = quadsim_jax.make(input_cap=0.5, soft_rate_limit=6, mass=None, inertia=jnp.array([0.02, 0.02, 0.03]))
    np.testing.assert_array_equal(np.asarray(env.params.input_cap), np.float32([0.5, 0.5, 0.5]))
    np.testing.assert_array_equal(np.asarray(env.params.soft_rate_limit), np.float32([6, 6, 6]))
    assert float(env.params.mass) == np.float32(1.587)  # None keeps the default
    # The README's bounds themselves are accepted.
    quadsim_jax.make(input_cap=1e-6, soft_rate_limit=1e4, q_coeffs=1e6, r_coeffs=1e-6, actuator_tau=0.0)
    quadsim_jax.make(measurement_noise_var=0.0, process_noise_var=1e4, inertia=1e3, action_delay=1000)
    quadsim_jax.make(inertia_randomization=0.999, motor_randomization=0.5)


def test_unknown_keyword_is_a_type_error_naming_it():
    with pytest.raises(TypeError, match="unknown parameter.*inertiaa"):
        quadsim_jax.make(inertiaa=1.0)
    with pytest.raises(TypeError, match="unknown parameter.*massive"):
        make_params(massive=1.0)


def test_make_params_validates_alone():
    with pytest.raises(TypeError, match="mass"):
        make_params(mass="1.5")
    with pytest.raises(ValueError, match="input_cap"):
        make_params(input_cap=1e-30)


# --- float32 against float64: values are judged after the conversion to the working dtype ------------------


def test_float32_overflow_is_refused_as_non_finite_and_float64_as_out_of_range():
    message = _raises(ValueError, "inertia", (1e39, 0.02, 0.03), inertia=(1e39, 0.02, 0.03))
    assert "float32" in message and "inf" in message
    message = _raises(ValueError, "mass", 3.5e38, mass=3.5e38)  # finite in float64, inf in float32
    assert "float32" in message
    with jax.enable_x64(True):
        message = _raises(ValueError, "inertia", (1e39, 0.02, 0.03), inertia=(1e39, 0.02, 0.03))
        assert "float32" not in message and "1e3" in message
        _raises(ValueError, "mass", 3.5e38, mass=3.5e38)


def test_float32_underflow_to_zero_is_refused_in_both_dtypes():
    for x64 in (False, True):
        with jax.enable_x64(x64):
            _raises(ValueError, "mass", 1e-50, mass=1e-50)
            _raises(ValueError, "inertia", (1e-46, 0.02, 0.03), inertia=(1e-46, 0.02, 0.03))


@pytest.mark.parametrize(
    "field, value",
    [
        ("input_cap", 1 + 1e-9),  # rounds to exactly 1 in float32
        ("mass", 1e-3 * (1 - 1e-9)),  # rounds to float32(1e-3), the lower bound
        ("soft_rate_limit", 1e4 * (1 + 1e-9)),  # rounds to the upper bound
    ],
)
def test_values_rounding_onto_a_bound_are_accepted_in_float32_and_refused_in_float64(field, value):
    env = quadsim_jax.make(**{field: value})
    assert env.params.mass.dtype == jnp.float32
    with jax.enable_x64(True):
        _raises(ValueError, field, value, **{field: value})


def test_randomisation_width_rounding_to_one_in_float32_is_refused():
    value = 1 - 1e-9
    _raises(ValueError, "inertia_randomization", value, inertia_randomization=value)
    with jax.enable_x64(True):
        assert quadsim_jax.make(inertia_randomization=value).config.inertia_randomization == value


def test_float64_params_keep_float64():
    with jax.enable_x64(True):
        env = quadsim_jax.make(mass=1.5)
        assert env.params.mass.dtype == jnp.float64 and float(env.params.mass) == 1.5


# --- angles ---------------------------------------------------------------------------------------------------


def _same_angle(a, b, atol):
    return np.all(np.abs(np.angle(np.exp(1j * (np.asarray(a, np.float64) - np.asarray(b, np.float64))))) <= atol)


def test_initial_state_angles_are_wrapped_at_reset():
    given = (10.0, 0.5, -10.0, 0.0, 100.0, -1.0)
    env = quadsim_jax.make(initial_state=given)
    x = np.asarray(env.reset(jax.random.key(0)).x)
    pi = np.float32(np.pi)
    assert np.all((x[::2] >= -pi) & (x[::2] < pi)), x
    assert _same_angle(x[::2], given[::2], 1e-5)
    np.testing.assert_array_equal(x[1::2], np.float32(given[1::2]))
    # Params handed to reset (traced, never validated) are wrapped too.
    raw = env.params.replace(initial_state=jnp.asarray(given, jnp.float32))
    x = np.asarray(jax.jit(env.reset)(jax.random.key(0), raw).x)
    assert np.all((x[::2] >= -pi) & (x[::2] < pi)) and _same_angle(x[::2], given[::2], 1e-5)


def test_reference_angles_are_wrapped_at_make_and_in_range_angles_keep_their_bits():
    env = quadsim_jax.make(reference=(7.0, 0.0, -7.0, 1.0, 1e30, 0.0))
    ref = np.asarray(env.params.reference)
    pi = np.float32(np.pi)
    assert np.all((ref[::2] >= -pi) & (ref[::2] < pi)) and _same_angle(ref[:4:2], (7.0, -7.0), 1e-5)
    assert ref[3] == 1.0
    np.testing.assert_array_equal(np.asarray(env.reset(jax.random.key(0)).reference), ref)
    paper = quadsim_jax.make_paper_eval()
    np.testing.assert_array_equal(np.asarray(paper.params.initial_state)[0], np.float32(np.pi / 4))
    np.testing.assert_array_equal(np.asarray(paper.reset(jax.random.key(0)).x)[0], np.float32(np.pi / 4))
    np.testing.assert_array_equal(np.asarray(paper.params.reference), np.float32([1, 0, 1, 0, 1, 0]))


@pytest.mark.parametrize("x64", [False, True], ids=["float32", "float64"])
def test_wrap_angle_lands_in_range_for_every_finite_input(x64):
    with jax.enable_x64(x64):
        dtype = np.float64 if x64 else np.float32
        info = np.finfo(dtype)
        exponents = np.arange(info.minexp, info.maxexp)
        mantissas = np.random.default_rng(0).uniform(1, 2, (exponents.size, 64))
        magnitudes = np.ldexp(mantissas, exponents[:, None]).astype(dtype).ravel()
        specials = np.array([info.max, info.tiny, info.smallest_subnormal, 1e8, 3 * np.pi, np.pi, 0.0], dtype)
        angles = np.concatenate([magnitudes, -magnitudes, specials, -specials])
        angles = angles[np.isfinite(angles)]
        wrapped = np.asarray(jax.jit(dynamics.wrap_angle)(jnp.asarray(angles)))
        pi = dtype(np.pi)
        outside = ~((wrapped >= -pi) & (wrapped < pi))
        assert not outside.any(), angles[outside][:10]
        # Where the float spacing is well below a turn, the wrapped angle is the given one modulo 2 pi.
        ordinary = np.abs(angles) < 1e3
        assert _same_angle(wrapped[ordinary], angles[ordinary], 1e-4 if not x64 else 1e-12)
        assert np.all(np.isnan(np.asarray(dynamics.wrap_angle(jnp.asarray([np.nan, np.inf, -np.inf], dtype)))))


def test_wrap_angle_keeps_the_floor_formula_bits_for_ordinary_angles():
    """Training figures depend on wrap_angle: for |a| < 100 it must give the floor formula's result bit for
    bit wherever that result is inside [-pi, pi)."""
    angles = jnp.asarray(
        np.concatenate([np.linspace(-100, 100, 400_001), np.random.default_rng(1).uniform(-4, 4, 100_000)]), jnp.float32
    )

    def floor_formula(a):
        shifted = a + np.pi
        return shifted - (2.0 * np.pi) * jnp.floor(shifted * (0.5 / np.pi)) - np.pi

    before = np.asarray(jax.jit(floor_formula)(angles))
    after = np.asarray(jax.jit(dynamics.wrap_angle)(angles))
    inside = (before >= -np.float32(np.pi)) & (before < np.float32(np.pi))
    np.testing.assert_array_equal(after[inside].view(np.uint32), before[inside].view(np.uint32))
    assert _same_angle(after[~inside], before[~inside], 1e-6)


# --- actions --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(), (1,), (2, 3), (3, 1), (4,), (0,)], ids=str)
@pytest.mark.parametrize("method", ["step", "step_autoreset"])
@pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])
def test_wrong_action_shapes_are_value_errors_naming_the_shape(shape, method, jit):
    env = quadsim_jax.make()
    state = env.reset(jax.random.key(0))
    fn = getattr(env, method)
    fn = jax.jit(fn) if jit else fn
    with pytest.raises(ValueError) as info:
        fn(state, jnp.zeros(shape))
    message = str(info.value)
    assert "action" in message and str(shape) in message and "jax.vmap" in message, message


def test_batched_actions_go_through_vmap():
    env = quadsim_jax.make()
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 4))
    after = jax.vmap(env.step)(states, jnp.full((4, 3), 0.5))
    assert after.x.shape == (4, 6)
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        env.step(env.reset(jax.random.key(0)), jnp.full((4, 3), 0.5))


def test_non_numeric_action_is_a_type_error():
    env = quadsim_jax.make()
    with pytest.raises(TypeError, match="action"):
        env.step(env.reset(jax.random.key(0)), jnp.array([True, False, True]))


# --- non-finite steps -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_terminates_with_finite_reward_and_observation(bad):
    env = quadsim_jax.make(stochastic=True)
    state = env.reset(jax.random.key(0))
    state = state.replace(x=state.x.at[3].set(bad))
    after = jax.jit(env.step)(state, jnp.zeros(3))
    assert bool(after.terminated) and not bool(after.truncated)
    assert float(after.reward) == -1.0
    assert np.all(np.isfinite(np.asarray(after.obs)))
    assert not np.all(np.isfinite(np.asarray(after.x)))  # kept for diagnosis
    # An auto-reset starts afresh from the initial state.
    fresh, final_obs = jax.jit(env.step_autoreset)(state, jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(final_obs)))
    assert bool(fresh.terminated) and np.all(np.isfinite(np.asarray(fresh.x))) and int(fresh.step) == 0


def test_non_finite_reward_of_a_finite_state_terminates():
    """Rates of 1e18 rad/s are finite in float32, but their cost (q_c / soft^2) e^2 = 1e12 * 1e36 overflows."""
    env = quadsim_jax.make(nonlinear=False, terminate_on_soft_limit=False, soft_rate_limit=1e-3, q_coeffs=1e6)
    state = env.reset(jax.random.key(0))
    state = state.replace(x=jnp.asarray([0.0, 1e18, 0.0, 0.0, 0.0, 0.0], jnp.float32))
    after = jax.jit(env.step)(state, jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(after.x))) and np.all(np.isfinite(np.asarray(after.obs)))
    assert bool(after.terminated) and not bool(after.truncated) and float(after.reward) == -1.0
    # The same state under ordinary costs is finite and not terminated: termination came from the reward.
    mild = quadsim_jax.make(nonlinear=False, terminate_on_soft_limit=False, soft_rate_limit=1e4, q_coeffs=1e-6)
    state = mild.reset(jax.random.key(0)).replace(x=jnp.asarray([0.0, 1e15, 0.0, 0.0, 0.0, 0.0], jnp.float32))
    after = jax.jit(mild.step)(state, jnp.zeros(3))
    assert np.isfinite(float(after.reward)) and float(after.reward) < -1 and not bool(after.terminated)


def test_unvalidated_params_that_blow_up_terminate():
    """EnvParams given to reset are traced, so never validated: zero inertia divides by zero."""
    env = quadsim_jax.make(terminate_on_soft_limit=False)
    broken = env.params.replace(inertia=jnp.zeros(3, jnp.float32))
    state = jax.jit(env.reset)(jax.random.key(0), broken)
    after = jax.jit(env.step)(state, jnp.ones(3))
    assert bool(after.terminated) and float(after.reward) == -1.0 and np.all(np.isfinite(np.asarray(after.obs)))


def test_an_ordinary_noisy_step_stays_finite_and_running():
    env = quadsim_jax.make_paper_eval(nonlinear=True, stochastic=True)
    state = env.reset(jax.random.key(3))
    after = env.step(state, jnp.array([0.3, -0.2, 0.1]))
    e = np.asarray(after.reference - after.x, np.float64)
    e[::2] = np.angle(np.exp(1j * e[::2]))
    assert np.isfinite(float(after.reward)) and -1.0 < float(after.reward) < 0.0 and not bool(after.terminated)
    assert np.all(np.isfinite(np.asarray(after.obs))) and not np.allclose(np.asarray(after.obs), e)  # noisy obs
