"""Linear MPC (condensed box-constrained QP) and nonlinear shooting MPC, solved inside jit by FISTA.

Both minimise the env's own per-step cost over a horizon of N control steps in error coordinates
`e = reference - x` (the attitude relative to the reference follows the same dynamics as the attitude):
`sum_{k=1}^{N-1} e_k' Q e_k + e_N' P e_N + sum_{k=0}^{N-1} a_k' R a_k` with P the discrete LQR's DARE
solution, subject to `|a_k| <= 1` (the env's input bounds in normalised units). With bounds that never bind
the linear MPC's first move is the discrete LQR's.

Solver: accelerated projected gradient (FISTA with gradient restart) on the action sequence, step 1/L with L
the largest eigenvalue of the condensed linear Hessian. It stops when the fixed-point residual
`max |a_{i+1} - a_i|` falls to `tol` or after `max_iter` iterations, and warm-starts from the previous
solution shifted by one step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import dynamics
from quadsim_jax.controllers.linear import LinearModel, dlqr, linear_model
from quadsim_jax.env import QuadSimEnv
from quadsim_jax.integrators import TABLEAUX, rk_step
from quadsim_jax.rollout import Policy

HORIZON = 25  # control steps (0.5 s at 50 Hz)
TOL = 1e-5  # fixed-point residual in normalised action units
MAX_ITER = 500
NMPC_HORIZON = 25
NMPC_MAX_ITER = 100


class MPCState(NamedTuple):
    """Warm start: the last solution, (N, 3) normalised actions, and the last solve's iteration count."""

    plan: jax.Array
    iterations: jax.Array


class NMPCState(NamedTuple):
    """`MPCState` with the model's memory of what the env does not show: the commands sent but not yet applied
    and the torque the actuator lag has reached (N m)."""

    plan: jax.Array  # (N, 3)
    iterations: jax.Array  # ()
    pending: jax.Array  # (action_delay, 3) commands in flight, oldest first
    torque: jax.Array  # (3,) estimated torque at the last step's end


class CondensedQP(NamedTuple):
    """`min 0.5 A'HA + (F e0)'A` over the stacked actions A, with the prediction `E = Phi e0 + Gamma A`."""

    hessian: np.ndarray  # (3N, 3N)
    linear: np.ndarray  # (3N, 6)
    lipschitz: float
    terminal: np.ndarray  # (6, 6) DARE solution P


def condense(model: LinearModel, horizon: int) -> CondensedQP:
    """The condensed QP of the linear model in error coordinates `e' = Ad e - Bd a`."""
    if not (isinstance(horizon, int) and horizon >= 1):
        raise ValueError(f"horizon must be a whole number of control steps >= 1; got {horizon!r}")
    n, m = model.bd.shape
    _, p = dlqr(model.ad, model.bd, model.q, model.r)
    powers = [np.linalg.matrix_power(model.ad, j) for j in range(horizon + 1)]
    phi = np.vstack(powers[1:])
    gamma = np.zeros((horizon * n, horizon * m))
    for j in range(1, horizon + 1):
        for i in range(j):
            gamma[(j - 1) * n : j * n, i * m : (i + 1) * m] = -powers[j - 1 - i] @ model.bd
    weights = np.kron(np.eye(horizon), model.q)
    weights[-n:, -n:] = p
    hessian = gamma.T @ weights @ gamma + np.kron(np.eye(horizon), model.r)
    linear = gamma.T @ weights @ phi
    return CondensedQP(hessian, linear, float(np.linalg.eigvalsh(hessian)[-1]), p)


def fista_box(
    grad: Callable[[jax.Array], jax.Array], x0: jax.Array, step: float, tol: float, max_iter: int
) -> tuple[jax.Array, jax.Array]:
    """Minimises a smooth function over the box [-1, 1]^n by FISTA; returns the solution and iterations used."""

    def cond(carry):
        _, _, _, residual, i = carry
        return (residual > tol) & (i < max_iter)

    def body(carry):
        x, y, t, _, i = carry
        x_new = jnp.clip(y - step * grad(y), -1.0, 1.0)
        restart = jnp.vdot(y - x_new, x_new - x) > 0
        t_new = jnp.where(restart, 1.0, 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t)))
        momentum = jnp.where(restart, 0.0, (t - 1.0) / t_new)
        y_new = x_new + momentum * (x_new - x)
        residual = jnp.max(jnp.abs(x_new - x))
        return x_new, y_new, t_new, residual, i + 1

    dtype = x0.dtype
    init = (x0, x0, jnp.ones((), dtype), jnp.full((), jnp.inf, dtype), jnp.zeros((), jnp.int32))
    x, _, _, _, iterations = jax.lax.while_loop(cond, body, init)
    return x, iterations


def _shift(plan):
    return jnp.concatenate([plan[1:], plan[-1:]], axis=0)


def mpc(env: QuadSimEnv, horizon: int = HORIZON, tol: float = TOL, max_iter: int = MAX_ITER) -> Policy:
    """Linear MPC with input bounds on the condensed QP, solved to `tol` inside jit."""
    _check_solver(tol, max_iter)
    qp = condense(linear_model(env), horizon)
    dtype = env.params.mass.dtype
    hessian, linear = jnp.asarray(qp.hessian, dtype), jnp.asarray(qp.linear, dtype)
    step = 1.0 / qp.lipschitz

    def init(key):
        return MPCState(jnp.zeros((horizon, 3), dtype), jnp.zeros((), jnp.int32))

    def apply(state, obs):
        offset = linear @ obs
        plan, iterations = fista_box(
            lambda a: hessian @ a + offset, _shift(state.plan).reshape(-1), step, tol, max_iter
        )
        plan = plan.reshape(horizon, 3)
        return plan[0], MPCState(plan, iterations)

    return Policy(init=init, apply=apply)


def nmpc(env: QuadSimEnv, horizon: int = NMPC_HORIZON, tol: float = TOL, max_iter: int = NMPC_MAX_ITER) -> Policy:
    """Nonlinear MPC by single shooting on the rigid-body model, gradients by `jax.grad`, FISTA on the box.

    The prediction integrates the nonlinear field with the env's own tableau and substeps (deterministic, noise
    means zero), so on the nonlinear deterministic env it is exact. It models the env's structure too: its
    actuator lag (the torque state estimated from the controller's own commands), its action delay (the
    `action_delay` commands already sent run first, then the plan) and its motor saturation. The step 1/L uses
    the linear model's Lipschitz constant.
    """
    _check_solver(tol, max_iter)
    model = linear_model(env)
    qp = condense(model, horizon)
    dtype = env.params.mass.dtype
    params = env.params
    q_diag = jnp.asarray(np.diag(model.q), dtype)
    r_diag = jnp.asarray(np.diag(model.r), dtype)
    terminal = jnp.asarray(qp.terminal, dtype)
    u_limit = jnp.asarray(model.u_limit, dtype)
    tableau = TABLEAUX[env.config.integrator]
    field = dynamics.attitude_field(True)
    h = 1.0 / env.config.sim_freq
    substeps, delay, saturated = env.config.substeps, env.config.action_delay, env.config.motor_saturation
    tau = float(params.actuator_tau)
    lag = float(-np.expm1(-h / tau)) if tau > 0 else None  # the env's torque update per substep (weakly typed)
    step = 1.0 / qp.lipschitz

    def advance(carry, action):
        z, torque = carry
        command = action * u_limit
        if saturated:
            command = dynamics.saturate_at_motors(command, params)

        def substep(_, c):
            z, u = c
            u = command if lag is None else u + lag * (command - u)
            return rk_step(tableau, lambda y: field(y, u, params), z, jnp.asarray(h, dtype)), u

        z, torque = jax.lax.fori_loop(0, substeps, substep, (z, torque))
        return (z, torque), dynamics.join(z)

    def cost(actions, relative, pending, torque):
        _, states = jax.lax.scan(advance, (dynamics.split(relative), torque), jnp.concatenate([pending, actions]))
        states = states[delay:]  # those the plan acts on
        stage = jnp.sum(q_diag * states[:-1] ** 2) + jnp.sum(r_diag * actions**2)
        return 0.5 * (stage + states[-1] @ terminal @ states[-1])

    def init(key):
        zeros = jnp.zeros((horizon, 3), dtype)
        return NMPCState(zeros, jnp.zeros((), jnp.int32), jnp.zeros((delay, 3), dtype), jnp.zeros(3, dtype))

    def apply(state, obs):
        relative = -obs
        grad = lambda a: jax.grad(cost)(a.reshape(horizon, 3), relative, state.pending, state.torque)  # noqa: E731
        plan, iterations = fista_box(lambda a: grad(a).reshape(-1), _shift(state.plan).reshape(-1), step, tol, max_iter)
        plan = plan.reshape(horizon, 3)
        sent = jnp.concatenate([state.pending, plan[:1]])
        (_, torque), _ = advance((dynamics.split(relative), state.torque), sent[0])
        return plan[0], NMPCState(plan, iterations, sent[1:], torque)

    return Policy(init=init, apply=apply)


def _check_solver(tol, max_iter):
    if not tol > 0:
        raise ValueError(f"tol must be a positive residual in normalised action units; got {tol!r}")
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter must be a whole number >= 1; got {max_iter!r}")
