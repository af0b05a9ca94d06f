"""Classical controllers against scipy's Riccati solutions, closed forms and numpy restatements."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.signal

from quadsim_jax import controllers as ctl
from quadsim_jax import make, make_paper_eval, rollout
from quadsim_jax.agents.configs import TRAIN_COSTS
from quadsim_jax.controllers.mpc import MAX_ITER
from quadsim_jax.evaluation.metrics import episode_metrics
from tests import paper_reference as ref

# The model and cost from the spec's numbers (paper Tables 1 and 2), independent of the package.
INERTIA = np.array([0.0213, 0.02217, 0.0282])
U_MAX = np.array([1.2568, 1.2568, 0.21449])
Q_DIAG = np.array([200, 1, 200, 1, 200, 1]) / np.array([np.pi, 35, np.pi, 35, np.pi, 35]) ** 2
R_DIAG = np.array([10.0, 10.0, 10.0])  # r_c / U_max^2 in torque units is r_c in action units
NORMALISER = 200 * 3 + 3 + 30
DT = 0.02


def _spec_model():
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    b = np.zeros((6, 3))
    b[[1, 3, 5], [0, 1, 2]] = U_MAX / INERTIA
    ad, bd, *_ = scipy.signal.cont2discrete((a, b, np.eye(6), np.zeros((6, 3))), DT, method="zoh")
    return a, b, ad, bd


@pytest.fixture(scope="module")
def linear_env():
    return make_paper_eval()


def test_model_matches_spec_discretisation(linear_env):
    model = ctl.linear_model(linear_env)
    a, b, ad, bd = _spec_model()
    np.testing.assert_allclose(model.b, b, rtol=1e-4)
    np.testing.assert_allclose(model.ad, ad, atol=1e-12)
    np.testing.assert_allclose(model.bd, bd, rtol=1e-4)
    np.testing.assert_allclose(np.diag(model.q), Q_DIAG, rtol=1e-6)
    np.testing.assert_allclose(np.diag(model.r), R_DIAG, rtol=1e-6)


def test_riccati_residuals_and_closed_loop_stability(linear_env):
    a, b, ad, bd = _spec_model()
    q, r = np.diag(Q_DIAG), np.diag(R_DIAG)
    k = ctl.lqr_gain(linear_env, discrete=True)
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    # DARE: P = Ad'P Ad - Ad'P Bd (R + Bd'P Bd)^-1 Bd'P Ad + Q, with K = (R + Bd'P Bd)^-1 Bd'P Ad.
    residual = ad.T @ p @ ad - p - ad.T @ p @ bd @ k + q
    assert np.max(np.abs(residual)) < 1e-4 * np.max(np.abs(p))
    assert np.max(np.abs(np.linalg.eigvals(ad - bd @ k))) < 1.0
    kc = ctl.lqr_gain(linear_env, discrete=False)
    pc = scipy.linalg.solve_continuous_are(a, b, q, r)
    residual = a.T @ pc + pc @ a - pc @ b @ kc + q
    assert np.max(np.abs(residual)) < 1e-4 * np.max(np.abs(pc))
    assert np.max(np.linalg.eigvals(a - b @ kc).real) < 0.0


def test_lqr_total_reward_matches_dare_value_on_unsaturated_step():
    env = make_paper_eval(reference=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # phi step only: the bounds never bind
    trajectory, _ = rollout(env, ctl.lqr(env), jax.random.PRNGKey(0))
    assert float(jnp.max(jnp.abs(trajectory.action))) < 1.0
    _, _, ad, bd = _spec_model()
    p = scipy.linalg.solve_discrete_are(ad, bd, np.diag(Q_DIAG), np.diag(R_DIAG))
    e0 = np.array([1.0 - np.pi / 4, 0, 0, 0, 0, 0])
    # Sum over steps of e_{k+1}'Q e_{k+1} + a_k'R a_k is V(e0) - e0'Q e0 = e0'(P - Q)e0 (infinite horizon).
    expected = -(e0 @ p @ e0 - e0 @ np.diag(Q_DIAG) @ e0) / NORMALISER
    assert float(trajectory.total_reward) == pytest.approx(expected, rel=1e-3)


def test_lqr_paper_test_matches_numpy_clipped_closed_loop(linear_env):
    trajectory, _ = rollout(linear_env, ctl.lqr(linear_env), jax.random.PRNGKey(0))
    _, total = ref.lqr_paper_step()
    assert float(trajectory.total_reward) == pytest.approx(total, rel=1e-3)


@pytest.mark.parametrize(
    "costs, rise",
    [({}, 0.2353), (TRAIN_COSTS["apg"], 0.1516), (TRAIN_COSTS["ppo"], 0.1874), (TRAIN_COSTS["sac"], 0.1874)],
    ids=["paper", "apg", "ppo", "sac"],
)
def test_the_lqrs_of_the_training_costs_rise_within_table_3s_0_22_s_where_the_papers_does_not(costs, rise):
    """Table 3's test (linear, phi from pi/4 to 1) of the clipped LQR of a cost, in numpy on the spec's model, and
    its paper reward: APG's training cost rises in 0.152 s and still scores -0.972 on the paper's reward, PPO's and
    SAC's in 0.187 s at -0.936."""
    phi, total = ref.lqr_paper_step(costs.get("q_coeffs", ref.Q_C), costs.get("r_coeffs", ref.R_C))
    assert ref.rise_time(phi) == pytest.approx(rise, abs=1e-4)
    assert (rise <= 0.22) == bool(costs) and ref.overshoot(phi) <= 5.0 and total >= -0.975
    env = make_paper_eval()  # the package's LQR of that cost on the paper's test: the same rise and reward
    trajectory, _ = rollout(env, ctl.lqr(make_paper_eval(**costs)), jax.random.PRNGKey(0))
    assert float(episode_metrics(trajectory)["rise_time_phi"]) == pytest.approx(rise, abs=1e-3)
    assert float(trajectory.total_reward) == pytest.approx(total, rel=1e-3)


def test_lqg_estimate_beats_raw_measurement():
    env = make_paper_eval(stochastic=True)
    policy = ctl.lqg(env)

    def body(carry, _):
        state, pstate = carry
        action, pstate = policy.apply(pstate, state.obs)
        truth = state.reference - state.x
        out = (pstate.estimate - truth, state.obs - truth)
        return (env.step(state, action), pstate), out

    start = (env.reset(jax.random.PRNGKey(3)), policy.init(jax.random.PRNGKey(4)))
    _, (filtered, raw) = jax.jit(lambda c: jax.lax.scan(body, c, None, length=250))(start)
    filtered, raw = np.asarray(filtered)[20:], np.asarray(raw)[20:]  # past the filter's start-up
    rms_filtered = np.sqrt(np.mean(filtered**2, axis=0))
    rms_raw = np.sqrt(np.mean(raw**2, axis=0))
    assert rms_raw[0] == pytest.approx(0.1, rel=0.25)  # measurement noise std sqrt(0.01)
    assert np.all(rms_filtered < 0.7 * rms_raw)


def _dlqr_gain():
    _, _, ad, bd = _spec_model()
    p = scipy.linalg.solve_discrete_are(ad, bd, np.diag(Q_DIAG), np.diag(R_DIAG))
    return np.linalg.solve(np.diag(R_DIAG) + bd.T @ p @ bd, bd.T @ p @ ad)


@pytest.mark.parametrize("factory,kwargs", [(ctl.mpc, {}), (ctl.nmpc, {"horizon": 15, "max_iter": 400})])
def test_mpc_matches_lqr_when_bounds_never_bind(factory, kwargs):
    env = make_paper_eval(nonlinear=factory is ctl.nmpc)
    policy = factory(env, tol=1e-6, **kwargs)
    obs = 0.05 * jax.random.normal(jax.random.PRNGKey(1), (8, 6))
    if factory is ctl.nmpc:
        obs = obs.at[:, 2:].set(0.0)  # one axis moving: the gyroscopic terms vanish and the models agree
    actions, states = jax.jit(jax.vmap(lambda o: policy.apply(policy.init(None), o)))(obs)
    expected = np.asarray(obs) @ _dlqr_gain().T
    assert np.max(np.abs(expected)) < 1.0
    assert np.all(np.asarray(states.iterations) < kwargs.get("max_iter", MAX_ITER))
    # Terminal cost P makes the horizon exact; FISTA's residual 1e-6 leaves about 1e-4 on the first move.
    np.testing.assert_allclose(np.asarray(actions), expected, atol=2e-4)


def test_mpc_with_binding_bounds_stays_inside_and_beats_clipped_lqr():
    env = make_paper_eval(input_cap=0.15, reference=(2.5, 0.0, -2.5, 0.0, 3.0, 0.0))
    lqr_traj, _ = rollout(env, ctl.lqr(env), jax.random.PRNGKey(0))
    policy = ctl.mpc(env)
    mpc_traj, _ = jax.jit(lambda k: rollout(env, policy, k))(jax.random.PRNGKey(0))
    assert int(jnp.sum(jnp.abs(lqr_traj.action) >= 1.0)) >= 20  # the bounds do bind
    assert float(jnp.max(jnp.abs(mpc_traj.action))) <= 1.0
    assert float(mpc_traj.total_reward) >= float(lqr_traj.total_reward) - 1e-5 * abs(float(lqr_traj.total_reward))


def test_mpc_solution_matches_scipy_bounded_qp(linear_env):
    model = ctl.linear_model(linear_env)
    qp = ctl.condense(model, 10)
    e0 = np.array([1.0, 2.0, -2.0, 0.0, 3.0, -1.0])
    reference = scipy.optimize.minimize(
        lambda a: 0.5 * a @ qp.hessian @ a + (qp.linear @ e0) @ a,
        np.zeros(30),
        jac=lambda a: qp.hessian @ a + qp.linear @ e0,
        bounds=[(-1, 1)] * 30,
        method="L-BFGS-B",
        options={"ftol": 1e-14, "gtol": 1e-10, "maxiter": 10_000},
    )
    hessian, offset = jnp.asarray(qp.hessian), jnp.asarray(qp.linear @ e0)
    solution, _ = ctl.fista_box(lambda a: hessian @ a + offset, jnp.zeros(30), 1.0 / qp.lipschitz, 1e-7, 5000)
    solution = np.asarray(solution, np.float64)
    assert np.max(np.abs(solution)) <= 1.0 and np.any(np.abs(reference.x) > 0.999)
    objective = 0.5 * solution @ qp.hessian @ solution + (qp.linear @ e0) @ solution
    assert objective <= reference.fun + 1e-4 * abs(reference.fun)
    np.testing.assert_allclose(solution, reference.x, atol=1e-3)


def test_pid_gains_place_a_triple_pole(linear_env):
    gains = ctl.pid_gains(linear_env, pole=4.0)
    for axis in range(3):
        # Unsaturated closed loop of a double integrator: s^3 + kd/I s^2 + kp/I s + ki/I = (s + 4)^3.
        coefficients = np.array([1.0, gains.kd[axis], gains.kp[axis], gains.ki[axis]]) / [1, *[INERTIA[axis]] * 3]
        np.testing.assert_allclose(coefficients, np.poly([-4.0, -4.0, -4.0]), rtol=1e-6)


def test_pid_matches_numpy_restatement_with_anti_windup(linear_env):
    policy = ctl.pid(linear_env)
    gains = ctl.pid_gains(linear_env)
    obs = np.array(3.0 * jax.random.normal(jax.random.PRNGKey(2), (40, 6)), np.float32)
    obs[:20, [0, 2, 4]] = np.abs(obs[:20, [0, 2, 4]])  # large positive errors: saturation and windup

    def scan(state, o):
        action, state = policy.apply(state, o)
        return state, action

    _, actions = jax.lax.scan(scan, policy.init(None), jnp.asarray(obs))
    integral = np.zeros(3)
    expected = []
    for o in obs.astype(np.float64):
        e, de = o[[0, 2, 4]], o[[1, 3, 5]]
        candidate = integral + e * DT
        raw = (gains.kp * e + gains.ki * candidate + gains.kd * de) / U_MAX
        keep = (np.abs(raw) > 1) & (np.sign(raw) == np.sign(e))
        integral = np.where(keep, integral, candidate)
        expected.append(np.clip((gains.kp * e + gains.ki * integral + gains.kd * de) / U_MAX, -1, 1))
    np.testing.assert_allclose(np.asarray(actions), np.array(expected), atol=2e-4)


@pytest.mark.parametrize("name", list(ctl.CONTROLLERS))
def test_controllers_are_vmappable_policies(name):
    env = make(nonlinear=True, t_end=0.2)
    policy = ctl.CONTROLLERS[name](env)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    trajectory, _ = jax.jit(jax.vmap(lambda k: rollout(env, policy, k)))(keys)
    assert trajectory.action.shape == (3, 10, 3)
    assert bool(jnp.all(jnp.abs(trajectory.action) <= 1.0))
    assert bool(jnp.all(jnp.isfinite(trajectory.x)))


def test_bad_controller_settings_raise(linear_env):
    with pytest.raises(ValueError, match="pole"):
        ctl.pid_gains(linear_env, pole=-1.0)
    with pytest.raises(ValueError, match="horizon"):
        ctl.mpc(linear_env, horizon=0)
    with pytest.raises(ValueError, match="tol"):
        ctl.nmpc(linear_env, tol=0.0)
    with pytest.raises(ValueError, match="measurement_noise_var"):
        ctl.lqg(make_paper_eval(stochastic=True, measurement_noise_var=0.0))


@pytest.mark.parametrize("nonlinear", [False, True])
def test_lqg_is_lqr_where_the_variant_has_no_noise(nonlinear):
    """The textbook limit: with exact measurements the Kalman estimate is the measurement."""
    env = make_paper_eval(nonlinear=nonlinear)
    lqg_policy, lqr_policy = ctl.lqg(env), ctl.lqr(env)
    lqg, _ = jax.jit(lambda k: rollout(env, lqg_policy, k))(jax.random.PRNGKey(0))
    lqr, _ = jax.jit(lambda k: rollout(env, lqr_policy, k))(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(lqg.x), np.asarray(lqr.x), atol=1e-5)
    assert float(lqg.total_reward) == pytest.approx(float(lqr.total_reward), rel=1e-5)
