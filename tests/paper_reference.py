"""A plain numpy/scipy restatement of the paper-era QuadSim env step (scipy RK45, max_step = 1/250)."""

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import solve_discrete_are

INERTIA = np.array([0.0213, 0.02217, 0.0282])
MASS, GRAVITY, ARM, B, K, W_MAX = 1.587, 9.81, 0.243, 3.7102e-5, 7.6933e-7, 494.27
W_MIN2 = MASS * GRAVITY / (4 * B)
U_MAX = np.array([ARM * B * (W_MAX**2 - W_MIN2), ARM * B * (W_MAX**2 - W_MIN2), 2 * K * (W_MAX**2 - W_MIN2)])
SOFT = np.array([np.pi, 35.0, np.pi, 35.0, np.pi, 35.0])
Q_C = np.array([200.0, 1, 200, 1, 200, 1])
R_C = np.array([10.0, 10, 10])
Q = np.diag(Q_C / SOFT**2)
R = np.diag(R_C / U_MAX**2)
DT = 0.02


def wrap(e):
    e = np.array(e, dtype=np.float64)
    e[::2] = (e[::2] + np.pi) % (2 * np.pi) - np.pi
    return e


def xdot(x, u, nonlinear):
    ixx, iyy, izz = INERTIA
    p, q, r = x[1], x[3], x[5]
    if nonlinear:
        pd, qd, rd = (
            ((iyy - izz) * q * r + u[0]) / ixx,
            ((izz - ixx) * p * r + u[1]) / iyy,
            ((ixx - iyy) * p * q + u[2]) / izz,
        )
    else:
        pd, qd, rd = u / INERTIA
    return np.array([p, pd, q, qd, r, rd])


class PaperQuadSim:
    """One env, stepped at 50 Hz with scipy's RK45 (max_step 1/250) as the paper did."""

    def __init__(self, nonlinear, x0, reference, dt=0.02, rtol=1e-3, atol=1e-6):
        self.nonlinear, self.dt, self.rtol, self.atol = nonlinear, dt, rtol, atol
        self.x = np.array(x0, dtype=np.float64)
        self.reference = np.array(reference, dtype=np.float64)

    def observe(self, v):
        return wrap(self.reference - (self.x + v))

    def step(self, action, w=None, v=None):
        w = np.zeros(6) if w is None else w
        v = np.zeros(6) if v is None else v
        u = np.clip(action, -1, 1) * U_MAX
        sol = solve_ivp(
            lambda t, x: xdot(x, u, self.nonlinear) + w,
            (0.0, self.dt),
            self.x,
            method="RK45",
            max_step=1 / 250,
            rtol=self.rtol,
            atol=self.atol,
        )
        self.x = wrap(sol.y[:, -1])
        e = wrap(self.reference - self.x)
        cost = (e @ Q @ e + u @ R @ u) / (Q_C.sum() + R_C.sum())
        return self.observe(v), -cost


def lqr_paper_step(q_c=Q_C, r_c=R_C, steps: int = 250) -> tuple[np.ndarray, float]:
    """The clipped discrete LQR of the cost `(q_c, r_c)` on the paper's linear test (from phi = pi/4 to the
    reference (1, 0, 1, 0, 1, 0)), over the exact ZOH of three double integrators in action units: phi after each
    step (the initial value first) and the total reward on the paper's cost."""
    ad, bd = np.eye(6), np.zeros((6, 3))
    for axis, b in enumerate(U_MAX / INERTIA):  # rad/s^2 per unit action
        ad[2 * axis, 2 * axis + 1] = DT
        bd[2 * axis : 2 * axis + 2, axis] = 0.5 * b * DT**2, b * DT
    p = solve_discrete_are(ad, bd, np.diag(np.asarray(q_c) / SOFT**2), np.diag(r_c))
    gain = np.linalg.solve(np.diag(r_c) + bd.T @ p @ bd, bd.T @ p @ ad)
    x, reference, phi, total = np.array([np.pi / 4, 0, 0, 0, 0, 0]), np.array([1.0, 0, 1, 0, 1, 0]), [np.pi / 4], 0.0
    for _ in range(steps):
        action = np.clip(gain @ (reference - x), -1.0, 1.0)
        x = ad @ x + bd @ action
        e = reference - x
        total -= (e @ (Q_C / SOFT**2 * e) + action @ (R_C * action)) / (Q_C.sum() + R_C.sum())
        phi.append(x[0])
    return np.array(phi), total


def rise_time(phi: np.ndarray, start: float = np.pi / 4, target: float = 1.0) -> float:
    """10 % to 90 % of the step from `start`, each first crossing interpolated between its two samples."""
    s = (phi - start) / (target - start)

    def crossing(level, after=0):
        i = after + int(np.argmax(s[after:] >= level))
        return (i - 1 + (level - s[i - 1]) / (s[i] - s[i - 1])) * DT, i

    t10, after = crossing(0.1)
    return crossing(0.9, after)[0] - t10


def overshoot(phi: np.ndarray, start: float = np.pi / 4, target: float = 1.0) -> float:
    """The peak past `target` in percent of the step from `start` (0 if it never passes it)."""
    return 100.0 * max((phi.max() - target) / (target - start), 0.0)
