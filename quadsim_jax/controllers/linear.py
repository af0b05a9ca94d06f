"""The linear model in normalised action units, its zero-order-hold discretisation and the Riccati gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from quadsim_jax import dynamics
from quadsim_jax.config import ANGLE_INDEX
from quadsim_jax.env import QuadSimEnv

ANGLE_MASK = np.isin(np.arange(6), ANGLE_INDEX)


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """Float64 matrices of `xdot = A x + B a + w` with the action `a = u / u_limit`, and the env's cost.

    `ad, bd, gd` are the zero-order-hold discretisation over one control period (`gd` maps a process noise
    held over the period, as the env draws it); `q, r` weigh the error after a step and the action, so that
    `q, r` are the env's per-step cost in action units (`r = diag(r_c)`).
    """

    a: np.ndarray
    b: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    gd: np.ndarray
    q: np.ndarray
    r: np.ndarray
    dt: float
    u_limit: np.ndarray
    inertia: np.ndarray


def linear_model(env: QuadSimEnv) -> LinearModel:
    """The env's linear model, discretised at its control period, with its cost matrices."""
    params = env.params
    a, b_torque, _, _ = dynamics.state_space(params)
    u_limit = np.asarray(params.u_limit, np.float64)
    b = b_torque * u_limit
    dt = env.config.dt
    ad, bd, gd = zoh(a, b, dt)
    q = np.diag(np.asarray(params.q_matrix_diag, np.float64))
    r = np.diag(np.asarray(params.r_matrix_diag, np.float64) * u_limit**2)
    return LinearModel(a, b, ad, bd, gd, q, r, dt, u_limit, np.asarray(params.inertia, np.float64))


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation: `Ad = e^{A dt}`, `Bd = int_0^dt e^{A s} ds B`, `Gd = int_0^dt e^{A s} ds`."""
    n, m = b.shape
    block = np.zeros((2 * n + m, 2 * n + m))
    block[:n, :n] = a
    block[:n, n : n + m] = b
    block[:n, n + m :] = np.eye(n)
    expm = scipy.linalg.expm(block * dt)
    return expm[:n, :n], expm[:n, n : n + m], expm[:n, n + m :]


def dlqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR `a = -K x` and the DARE solution P."""
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    return k, p


def clqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous LQR `a = -K x` and the CARE solution P."""
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p), p


def kalman_gain(ad: np.ndarray, qn: np.ndarray, rn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman gain L (update `x += L (y - x)`, `C = I`) and the prior covariance P."""
    c = np.eye(ad.shape[0])
    p = scipy.linalg.solve_discrete_are(ad.T, c.T, qn, rn)
    gain = p @ c.T @ np.linalg.inv(c @ p @ c.T + rn)
    return gain, p
