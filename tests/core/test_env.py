"""Env behaviour: motors, rewards, episodes, reset modes, randomness, vmap, retracing and bad input."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import quadsim_jax
from quadsim_jax import dynamics
from quadsim_jax.env import exceeds_soft_limits
from tests.paper_reference import ARM, GRAVITY, MASS, Q_C, R_C, U_MAX, W_MAX, B, K, Q, R

PARAMS = quadsim_jax.make_params()


def test_motor_mixing_round_trip_and_hover_thrust():
    u = jnp.array([0.3, -0.5, 0.1])
    w2 = dynamics.rotor_speeds_squared(u, PARAMS)
    np.testing.assert_allclose(
        np.asarray(dynamics.torques_from_rotor_speeds_squared(w2, PARAMS)), u, rtol=1e-4, atol=1e-6
    )
    assert float(B * jnp.sum(w2)) == pytest.approx(MASS * GRAVITY, rel=1e-5)


def test_each_axis_maximum_is_reachable_alone_and_combined_maximum_saturates():
    for axis in range(3):
        u = jnp.zeros(3).at[axis].set(U_MAX[axis])
        w2 = np.asarray(dynamics.rotor_speeds_squared(u, PARAMS))
        # Half the speed-squared headroom goes to each rotor pair: (w_hover^2 + w_max^2) / 2 at most.
        assert w2.max() == pytest.approx((MASS * GRAVITY / (4 * B) + W_MAX**2) / 2, rel=1e-5) and w2.min() >= 0
        np.testing.assert_allclose(np.asarray(dynamics.saturate_at_motors(u, PARAMS)), u, rtol=1e-4, atol=1e-6)
    u = jnp.asarray(U_MAX)
    assert float(jnp.min(dynamics.rotor_speeds_squared(u, PARAMS))) < 0
    realised = np.asarray(dynamics.saturate_at_motors(u, PARAMS))
    u1, u2, u3 = U_MAX
    hover, db = MASS * GRAVITY / (4 * B), ARM * B
    w2 = np.array(
        [
            hover + u3 / (4 * K) + u2 / (2 * db),
            hover - u3 / (4 * K) - u1 / (2 * db),
            hover + u3 / (4 * K) - u2 / (2 * db),
            hover - u3 / (4 * K) + u1 / (2 * db),
        ]
    )
    w2 = np.clip(w2, 0, W_MAX**2)
    by_hand = [db * (w2[3] - w2[1]), db * (w2[0] - w2[2]), K * (w2[0] + w2[2] - w2[1] - w2[3])]
    np.testing.assert_allclose(realised, by_hand, rtol=1e-4)
    assert np.all(np.abs(realised) <= U_MAX * (1 + 1e-5)) and np.any(np.abs(realised) < 0.99 * U_MAX)


def test_rotation_matrix_is_orthonormal_and_matches_elementary_rotations():
    phi, theta, psi = 0.3, -0.7, 1.9

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    r = np.asarray(dynamics.rotation_matrix(phi, theta, psi))
    np.testing.assert_allclose(r, rz(psi) @ ry(theta) @ rx(phi), atol=1e-6)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-6)


def test_state_space_matrices():
    a, b, c, d = dynamics.state_space(PARAMS)
    x, u = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), np.array([0.01, -0.02, 0.03])
    np.testing.assert_allclose(
        a @ x + b @ u, np.asarray(dynamics.linear_field(jnp.asarray(x), jnp.asarray(u), PARAMS)), rtol=1e-6
    )
    assert np.array_equal(c, np.eye(6)) and not d.any()


def test_reward_by_hand():
    env = quadsim_jax.make(initial_state=[0.5, 0, 0, 0, 0, 0], reference=[1.0, 0, 0, 0, 0, 0], nonlinear=False)
    state = env.reset(jax.random.key(0))
    state = env.step(state, jnp.array([0.5, 0.0, 0.0]))
    e = np.asarray(state.reference - state.x)
    u = np.array([0.5 * U_MAX[0], 0, 0])
    expected = -(e @ Q @ e + u @ R @ u) / (Q_C.sum() + R_C.sum())
    assert float(state.reward) == pytest.approx(expected, rel=1e-5)
    # At the reference with no torque the cost vanishes; a full angle error of pi on one axis costs 200/613.
    at_rest = quadsim_jax.make(reference=[0.0] * 6).step(
        quadsim_jax.make(reference=[0.0] * 6).reset(jax.random.key(0)), jnp.zeros(3)
    )
    assert float(at_rest.reward) == 0.0
    far = quadsim_jax.env.reward(jnp.array([np.pi, 0, 0, 0, 0, 0]), jnp.zeros(3), PARAMS)
    assert float(far) == pytest.approx(-200.0 / 633.0, rel=1e-6)


def test_truncation_at_exactly_250_steps_and_not_termination():
    env = quadsim_jax.make()
    step = jax.jit(env.step)
    state = env.reset(jax.random.key(1))
    for i in range(1, 251):
        state = step(state, jnp.zeros(3))
        assert bool(state.truncated) == (i == 250)
        assert not bool(state.terminated)
    assert float(state.time) == pytest.approx(5.0)


def test_termination_on_soft_limit_violation_and_option_to_continue():
    fast = [0.0, 34.9, 0.0, 0.0, 0.0, 0.0]
    env = quadsim_jax.make(initial_state=fast, nonlinear=False)
    state = env.step(env.reset(jax.random.key(0)), jnp.array([1.0, 0, 0]))
    assert float(state.x[1]) > 35 and bool(state.terminated) and not bool(state.truncated)
    lenient = quadsim_jax.make(initial_state=fast, nonlinear=False, terminate_on_soft_limit=False)
    assert not bool(lenient.step(lenient.reset(jax.random.key(0)), jnp.array([1.0, 0, 0])).terminated)


def test_fresh_and_persistent_reset_modes():
    x0 = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    for mode, carries in (("fresh", False), ("persistent", True)):
        env = quadsim_jax.make(reset_mode=mode, initial_state=x0, nonlinear=False)
        state = env.reset(jax.random.key(0))
        for _ in range(10):
            state = env.step(state, jnp.zeros(3))
        nxt = env.next_episode(state)
        assert np.allclose(np.asarray(nxt.x), np.asarray(state.x)) == carries
        assert np.allclose(np.asarray(nxt.x), x0) != carries
        assert int(nxt.step) == 0 and not np.allclose(np.asarray(nxt.reference), np.asarray(state.reference))
    env = quadsim_jax.make(
        reset_mode="persistent", nonlinear=False, terminate_on_soft_limit=False, initial_state=[0, 34.9, 0, 0, 0, 0]
    )
    state = env.step(env.reset(jax.random.key(0)), jnp.array([1.0, 0, 0]))
    assert bool(exceeds_soft_limits(state.x, env.params_of(state)))
    np.testing.assert_allclose(np.asarray(env.next_episode(state).x), np.asarray(env.params.initial_state))


def test_auto_reset_draws_new_episodes_and_keeps_final_observation():
    env = quadsim_jax.make(t_end=0.1)
    step = jax.jit(env.step_autoreset)
    state = env.reset(jax.random.key(0))
    references = {tuple(np.asarray(state.reference).round(6))}
    for i in range(1, 16):
        before = state
        state, final_obs = step(state, jnp.array([0.2, -0.1, 0.3]))
        if i % 5 == 0:
            assert bool(state.truncated) and int(state.step) == 0
            assert not np.allclose(np.asarray(final_obs), np.asarray(state.obs))
            np.testing.assert_allclose(np.asarray(state.x), 0.0)
            references.add(tuple(np.asarray(state.reference).round(6)))
        else:
            assert int(state.step) == int(before.step) + 1
            np.testing.assert_array_equal(np.asarray(final_obs), np.asarray(state.obs))
    assert len(references) == 4


def test_a_plain_vmapped_batch_holds_no_params_and_steps_as_one_carrying_them():
    env = quadsim_jax.make(t_end=0.1)
    keys = jax.random.split(jax.random.key(1), 8)
    slim = jax.vmap(env.reset)(keys)
    assert slim.params is None and slim.measured is None
    carried = jax.vmap(env.reset, in_axes=(0, None))(keys, env.params)
    assert carried.params.inertia.shape == (8, 3)
    step = jax.jit(jax.vmap(lambda s, a: env.step_autoreset(s, a)[0]))
    a, b = slim, carried
    for _ in range(7):
        actions = jnp.full((8, 3), 0.3)
        a, b = step(a, actions), step(b, actions)
    assert a.params is None and int(a.step[0]) == 2
    np.testing.assert_array_equal(np.asarray(jax.random.key_data(a.key)), np.asarray(jax.random.key_data(b.key)))
    np.testing.assert_array_equal(np.asarray(a.step), np.asarray(b.step))
    # XLA compiles arithmetic on per-env and on shared parameters differently: equal to the last bits.
    for field in ("x", "obs", "reference", "torque", "reward"):
        np.testing.assert_allclose(np.asarray(getattr(a, field)), np.asarray(getattr(b, field)), rtol=1e-6, atol=1e-6)


def test_domain_randomisation_draws_per_env_parameters_within_ranges():
    env = quadsim_jax.make(inertia_randomization=0.2, motor_randomization=0.1)
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 256))
    ratio = np.asarray(states.params.inertia) / np.asarray(PARAMS.inertia)
    assert ratio.min() >= 0.8 and ratio.max() <= 1.2 and ratio.std() > 0.05
    b = np.asarray(states.params.thrust_coeff) / B
    assert b.min() >= 0.9 and b.max() <= 1.1 and len(np.unique(b)) == 256
    after, _ = jax.vmap(env.step_autoreset)(states.replace(step=states.step + 249), jnp.zeros((256, 3)))
    assert not np.allclose(np.asarray(after.params.inertia), np.asarray(states.params.inertia))


def test_reference_modes():
    keys = jax.random.split(jax.random.key(0), 512)
    refs = np.asarray(jax.vmap(quadsim_jax.make().reset)(keys).reference)
    assert np.all(refs[:, 1::2] == 0) and refs[:, ::2].min() >= -np.pi and refs[:, ::2].max() <= np.pi
    assert abs(refs[:, ::2].std() - 2 * np.pi / np.sqrt(12)) < 0.15
    one_axis = np.asarray(jax.vmap(quadsim_jax.make(reference_mode="random_axis").reset)(keys).reference)
    assert np.all(np.count_nonzero(one_axis, axis=1) == 1)
    assert set(np.argmax(np.abs(one_axis), axis=1)) == {0, 2, 4}
    constant = np.asarray(jax.vmap(quadsim_jax.make(reference=[1, 0, 1, 0, 1, 0]).reset)(keys).reference)
    assert np.all(constant == [1, 0, 1, 0, 1, 0])
    attitudes = np.asarray(jax.vmap(quadsim_jax.make(random_initial_attitude=True).reset)(keys).x)
    assert attitudes[:, ::2].std() > 1.5 and np.all(attitudes[:, 1::2] == 0)


def test_same_key_same_trajectory_and_different_keys_differ():
    env = quadsim_jax.make(stochastic=True)

    def run(key):
        def body(s, _):
            s = env.step(s, jnp.array([0.1, 0.2, -0.1]))
            return s, s.obs

        return jax.lax.scan(body, env.reset(key), None, length=20)[1]

    run = jax.jit(run)
    a, b, c = run(jax.random.key(1)), run(jax.random.key(1)), run(jax.random.key(2))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.allclose(np.asarray(a), np.asarray(c))


def test_vmapped_batch_equals_single_env_element_by_element():
    env = quadsim_jax.make(stochastic=True)
    keys = jax.random.split(jax.random.key(0), 8)
    actions = jax.random.uniform(jax.random.key(1), (8, 3), minval=-1, maxval=1)
    batch = jax.vmap(env.step)(jax.vmap(env.reset)(keys), actions)
    for i in range(8):
        single = env.step(env.reset(keys[i]), actions[i])
        for leaf_b, leaf_s in zip(jax.tree.leaves(batch), jax.tree.leaves(single)):
            if jnp.issubdtype(leaf_s.dtype, jax.dtypes.prng_key):
                leaf_b, leaf_s = jax.random.key_data(leaf_b), jax.random.key_data(leaf_s)
            np.testing.assert_allclose(np.asarray(leaf_b[i]), np.asarray(leaf_s), rtol=1e-6, atol=1e-6)


def test_chunked_batched_rollout_equals_the_single_env_rollouts():
    """`batched_rollout` in chunks (with a remainder chunk) gives the whole batch's and each env's own
    `rollout` (to float32 rounding: 20 noisy steps compiled for different batch shapes)."""
    env = quadsim_jax.make(stochastic=True)
    policy = quadsim_jax.stateless(lambda obs: jnp.clip(2.0 * obs[::2] + 0.1 * obs[1::2], -1.0, 1.0))
    key = jax.random.key(3)
    chunked, final = quadsim_jax.batched_rollout(env, policy, key, num_envs=7, num_steps=20, chunk_size=3)
    whole, _ = quadsim_jax.batched_rollout(env, policy, key, num_envs=7, num_steps=20)
    assert chunked.x.shape == (7, 21, 6) and final.x.shape == (7, 6) and final.action_queue.shape == (7, 0, 3)
    np.testing.assert_allclose(np.asarray(chunked.x), np.asarray(whole.x), rtol=1e-5, atol=1e-5)
    for i, k in enumerate(jax.random.split(key, 7)):
        single, _ = jax.jit(lambda k: quadsim_jax.rollout(env, policy, k, 20))(k)
        np.testing.assert_allclose(np.asarray(chunked.x[i]), np.asarray(single.x), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(chunked.reward[i]), np.asarray(single.reward), rtol=1e-5, atol=1e-8)


def test_no_retrace_across_steps():
    env = quadsim_jax.make(stochastic=True)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, action):
        return env.step(state, action)

    state = env.reset(jax.random.key(0))
    for i in range(5):
        state = step(state, jnp.full(3, 0.1 * i))
    chex.clear_trace_counter()


def test_measurement_and_process_noise_statistics():
    env = quadsim_jax.make(stochastic=True, process_noise_var=0.04)
    n = 20000
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), n))
    v = np.asarray(states.x_measured - states.x)
    se_mean, se_var = np.sqrt(0.01 / n), 0.01 * np.sqrt(2 / n)
    assert np.all(np.abs(v.mean(0)) < 5 * se_mean) and np.all(np.abs(v.var(0) - 0.01) < 5 * se_var)
    # Process noise held over one step of a linear model moves each rate by w * dt exactly.
    deterministic = quadsim_jax.make(stochastic=False)
    noisy = jax.vmap(env.step)(states, jnp.zeros((n, 3)))
    clean = jax.vmap(deterministic.step)(states, jnp.zeros((n, 3)))
    w = np.asarray(noisy.x - clean.x)[:, 1::2] / env.config.dt
    assert np.all(np.abs(w.mean(0)) < 5 * np.sqrt(0.04 / n)) and np.all(
        np.abs(w.var(0) - 0.04) < 5 * 0.04 * np.sqrt(2 / n)
    )


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(np.nan), st.just(-np.inf)),
        min_size=3,
        max_size=3,
    )
)
def test_state_stays_finite_under_extreme_and_non_finite_actions(values):
    with np.errstate(over="ignore"):
        action = np.asarray(values, np.float32)  # float64 beyond float32's range becomes +-inf here
    state = _STEP(_START, jnp.asarray(action))
    assert all(
        bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(state) if jnp.issubdtype(leaf.dtype, jnp.floating)
    )
    expected = np.where(np.isfinite(action), np.clip(action, -1, 1), 0.0) * np.asarray(PARAMS.u_limit)
    # XLA:CPU flushes subnormal float32 results to zero, hence the tiny absolute tolerance.
    np.testing.assert_allclose(np.asarray(state.torque), expected.astype(np.float32), rtol=1e-5, atol=1e-37)


_ENV = quadsim_jax.make(stochastic=True)
_STEP = jax.jit(_ENV.step)
_START = _ENV.reset(jax.random.key(0))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"inertia": [0.02, -0.01, 0.03]}, "inertia"),
        ({"mass": 0.0}, "mass"),
        ({"sim_freq": 0.0}, "sim_freq"),
        ({"control_freq": -1.0}, "control_freq"),
        ({"sim_freq": 240.0}, "sim_freq"),
        ({"process_noise_var": -0.1}, "process_noise_var"),
        ({"measurement_noise_var": [0.01] * 5 + [-1]}, "measurement_noise_var"),
        ({"t_start": 1.0, "t_end": 1.0}, "t_end"),
        ({"input_cap": 1.5}, "input_cap"),
        ({"input_cap": 0.0}, "input_cap"),
        ({"reference": [1.0, 0.0, 1.0]}, "reference"),
        ({"initial_state": [[0.0] * 6]}, "initial_state"),
        ({"integrator": "rk45"}, "integrator"),
        ({"reset_mode": "sometimes"}, "reset_mode"),
        ({"observation_scale": "unit"}, "observation_scale"),
        ({"action_delay": -1}, "action_delay"),
        ({"inertia_randomization": 1.0}, "inertia_randomization"),
        ({"w_max": 100.0}, "w_max"),
    ],
)
def test_invalid_configuration_raises_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        quadsim_jax.make(**kwargs)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unknown parameter"):
        quadsim_jax.make(inertiaa=1.0)


def test_input_cap_action_delay_and_actuator_lag():
    capped = quadsim_jax.make(input_cap=[0.5, 1.0, 1.0])
    state = capped.step(capped.reset(jax.random.key(0)), jnp.ones(3))
    np.testing.assert_allclose(np.asarray(state.torque), U_MAX * [0.5, 1, 1], rtol=1e-5)

    delayed = quadsim_jax.make(action_delay=2, nonlinear=False)
    state = delayed.reset(jax.random.key(0))
    torques = []
    for a in (0.1, 0.2, 0.3, 0.4):
        state = delayed.step(state, jnp.array([a, 0, 0]))
        torques.append(float(state.torque[0]) / U_MAX[0])
    np.testing.assert_allclose(torques, [0, 0, 0.1, 0.2], rtol=1e-5, atol=1e-7)

    tau = 0.05
    lagged = quadsim_jax.make(actuator_tau=tau, nonlinear=False)
    state = lagged.reset(jax.random.key(0))
    for _ in range(5):
        state = lagged.step(state, jnp.ones(3))
    # Per 1/250 s substep, u += (1 - exp(-h / tau)) (u_cmd - u): after n substeps u = u_cmd (1 - exp(-n h / tau)).
    np.testing.assert_allclose(np.asarray(state.torque), U_MAX * (1 - np.exp(-0.1 / tau)), rtol=1e-4)
