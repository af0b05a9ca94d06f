"""The integrator against tableau algebra, scipy's DOP853, closed forms and conserved quantities."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import quadsim_jax
from quadsim_jax import dynamics
from quadsim_jax.integrators import (
    DOPRI5,
    EULER,
    RK4,
    TABLEAUX,
    ButcherTableau,
    integrate,
    rk_step,
    second_order_rk_step,
)

INERTIA = np.array([0.0213, 0.02217, 0.0282])


def numpy_nonlinear_field(x, u, inertia=INERTIA):
    """The paper's Euler equations, restated in numpy."""
    ixx, iyy, izz = inertia
    p, q, r = x[1], x[3], x[5]
    return np.array(
        [
            p,
            ((iyy - izz) * q * r + u[0]) / ixx,
            q,
            ((izz - ixx) * p * r + u[1]) / iyy,
            r,
            ((ixx - iyy) * p * q + u[2]) / izz,
        ]
    )


def reference_solution(x0, u, t_end):
    sol = solve_ivp(lambda t, x: numpy_nonlinear_field(x, u), (0.0, t_end), x0, method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[:, -1]


@pytest.mark.parametrize("tableau", list(TABLEAUX.values()), ids=list(TABLEAUX))
def test_tableau_rows_sum_to_nodes_and_weights_to_one(tableau):
    for row, c in zip(tableau.a, tableau.c):
        assert sum(row) == pytest.approx(c, abs=1e-15)
    assert sum(tableau.b) == pytest.approx(1.0, abs=1e-15)


def test_dopri5_satisfies_fifth_order_conditions():
    a = np.zeros((6, 6))
    for i, row in enumerate(DOPRI5.a):
        a[i, : len(row)] = row
    b, c = np.array(DOPRI5.b), np.array(DOPRI5.c)
    # Order conditions of the bushy and tall trees up to order 5 (Butcher): sum b c^(k-1) = 1/k, b A c^3...
    for k in range(1, 6):
        assert b @ c ** (k - 1) == pytest.approx(1.0 / k, abs=1e-14)
    assert b @ (a @ c) == pytest.approx(1 / 6, abs=1e-14)
    assert b @ (c * (a @ c)) == pytest.approx(1 / 8, abs=1e-14)
    assert b @ (a @ c**2) == pytest.approx(1 / 12, abs=1e-14)
    assert b @ (a @ (a @ c)) == pytest.approx(1 / 24, abs=1e-14)
    assert b @ (a @ (a @ (a @ c))) == pytest.approx(1 / 120, abs=1e-14)
    assert b @ ((a @ c) ** 2) == pytest.approx(1 / 20, abs=1e-14)


@pytest.mark.parametrize("tableau", list(TABLEAUX.values()), ids=list(TABLEAUX))
def test_second_order_weights_follow_from_the_order_conditions(tableau):
    # b @ A @ 1 = b @ c = 1/2 for any method of order >= 2; A @ A @ 1 = A @ c.
    b_a, a2 = np.array(tableau.b_a), tableau.a_squared
    if tableau.order >= 2:
        assert b_a.sum() == pytest.approx(0.5, abs=1e-14)
    a = tableau.matrix
    np.testing.assert_allclose([sum(row) for row in a2], a @ np.array(tableau.c), atol=1e-14)
    if tableau is DOPRI5:
        # Dormand and Prince's simplifying condition sum_i b_i a_ij = b_j (1 - c_j): exact zeros stay zero.
        assert b_a.tolist() == pytest.approx((np.array(DOPRI5.b) * (1 - np.array(DOPRI5.c))).tolist(), abs=1e-15)
        assert b_a[1] == 0.0 and b_a[5] == 0.0


@pytest.mark.parametrize("tableau", list(TABLEAUX.values()), ids=list(TABLEAUX))
def test_second_order_step_equals_the_tableau_on_the_first_order_system(tableau):
    """A damped, driven pendulum whose acceleration depends on both q and v, with a drift on q'."""
    with jax.enable_x64(True):
        drift = jnp.array([0.3, -0.2])

        def g(q, v):
            return -9.0 * jnp.sin(q) - 0.4 * v + jnp.array([1.0, 0.5]) * v**2

        def first_order(z):
            q, v = z
            return v + drift, g(q, v)

        z = (jnp.array([0.7, -1.2]), jnp.array([2.0, 0.5]))
        for _ in range(20):
            expected = rk_step(tableau, first_order, z, 0.05)
            got = second_order_rk_step(tableau, g, z, 0.05, drift=drift)
            for e, o in zip(expected, got):
                np.testing.assert_allclose(np.asarray(o), np.asarray(e), rtol=1e-13, atol=1e-13)
            z = expected


def test_invalid_tableau_is_rejected_at_construction():
    with pytest.raises(ValueError, match="row 1 of a sums"):
        ButcherTableau("bad", a=((), (0.4,)), b=(0.5, 0.5), c=(0.0, 0.5), order=2)
    with pytest.raises(ValueError, match="weights b sum"):
        ButcherTableau("bad", a=((), (0.5,)), b=(0.5, 0.6), c=(0.0, 0.5), order=2)


def _integrate_np(tableau, x0, u, t_end, steps, params):
    field = dynamics.attitude_field(True)
    u = jnp.asarray(u)
    z = integrate(tableau, lambda z: field(z, u, params), dynamics.split(jnp.asarray(x0)), t_end / steps, steps)
    return np.array(dynamics.join(z))


@pytest.mark.parametrize("tableau, order", [(DOPRI5, 5), (RK4, 4), (EULER, 1)])
def test_measured_convergence_order_on_nonlinear_model(tableau, order):
    with jax.enable_x64(True):
        params = quadsim_jax.make_params()
        x0 = np.array([0.1, 6.0, -0.2, -8.0, 0.3, 7.0])
        u = np.array([0.3, -0.2, 0.1])
        exact = reference_solution(x0, u, 1.0)
        steps = [16, 32, 64] if order > 1 else [256, 512, 1024]
        errors = [np.max(np.abs(_integrate_np(tableau, x0, u, 1.0, n, params) - exact)) for n in steps]
    measured = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(measured - order) < 0.3), (errors, measured)


def _episode_against_dop853(dtype_x64):
    with jax.enable_x64(dtype_x64):
        env = quadsim_jax.make(
            nonlinear=True, terminate_on_soft_limit=False, initial_state=[0.3, 1.0, -0.2, -2.0, 0.1, 3.0]
        )
        actions = jax.random.uniform(jax.random.key(3), (env.config.episode_steps, 3), minval=-0.4, maxval=0.4)
        state = env.reset(jax.random.key(0))
        step = jax.jit(env.step)
        x = np.asarray(env.params.initial_state, dtype=np.float64)
        u_limit = np.asarray(env.params.u_limit, dtype=np.float64)
        worst = 0.0
        for a in actions:
            state = step(state, a)
            u = np.asarray(a, dtype=np.float64) * u_limit
            sol = solve_ivp(
                lambda t, y: numpy_nonlinear_field(y, u),  # noqa: B023
                (0.0, env.config.dt),
                x,
                method="DOP853",
                rtol=1e-12,
                atol=1e-12,
            )
            x = sol.y[:, -1]
            x[::2] = np.mod(x[::2] + np.pi, 2 * np.pi) - np.pi
            diff = np.asarray(state.x, dtype=np.float64) - x
            diff[::2] = np.mod(diff[::2] + np.pi, 2 * np.pi) - np.pi
            worst = max(worst, float(np.max(np.abs(diff))))
        return worst, state.x.dtype


@pytest.mark.parametrize("x64, tol", [(True, 1e-9), (False, 1e-5)], ids=["float64", "float32"])
def test_full_episode_matches_dop853_under_random_held_torques(x64, tol):
    worst, dtype = _episode_against_dop853(x64)
    assert dtype == (jnp.float64 if x64 else jnp.float32)
    assert worst < tol


def test_linear_model_matches_closed_form():
    with jax.enable_x64(True):
        env = quadsim_jax.make(
            nonlinear=False, terminate_on_soft_limit=False, initial_state=[0.2, 1.5, -0.4, -0.5, 0.1, 0.3]
        )
        state = env.reset(jax.random.key(0))
        a = jnp.array([0.05, -0.03, 0.08])
        steps = 100
        step = jax.jit(env.step)
        for _ in range(steps):
            state = step(state, a)
        t = steps * env.config.dt
        x0 = np.array(env.params.initial_state)
        accel = np.asarray(a * env.params.u_limit) / INERTIA
        angles = x0[::2] + x0[1::2] * t + 0.5 * accel * t**2
        rates = x0[1::2] + accel * t
        np.testing.assert_allclose(np.asarray(state.x[1::2]), rates, atol=1e-12)
        wrapped = np.mod(angles + np.pi, 2 * np.pi) - np.pi
        np.testing.assert_allclose(np.asarray(state.x[::2]), wrapped, atol=1e-11)


def test_torque_free_rigid_body_conserves_energy_and_momentum():
    with jax.enable_x64(True):
        params = quadsim_jax.make_params()
        x0 = jnp.array([0.0, 3.0, 0.0, -4.0, 0.0, 5.0])
        field = dynamics.attitude_field(True)
        zero = jnp.zeros(3)
        z = integrate(DOPRI5, lambda z: field(z, zero, params), dynamics.split(x0), 1.0 / 250, 5 * 250)
        x = dynamics.join(z)
        for invariant in (dynamics.rotational_energy, dynamics.angular_momentum_squared):
            before, after = float(invariant(x0, params)), float(invariant(x, params))
            assert abs(after - before) / before < 1e-10
        assert not np.allclose(np.asarray(x[1::2]), np.asarray(x0[1::2]), atol=1e-3)
