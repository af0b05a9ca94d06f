"""The paper's approach as the peer: one numpy env stepped at 50 Hz by scipy's `solve_ivp` (RK45, max_step 1/250).

The original QuadSim code passes `vectorized=True` to `solve_ivp`, with its vector field written over state
columns (a (6, k) state, the input repeated per column); scipy then evaluates every stage through that 2-D
path. `PaperStyleEnv(vectorized=True)` (the default, the peer of the speed ratios) makes the same call;
`vectorized=False` is a leaner restatement with a scalar field, measured beside it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from benchmarks.throughput import KD, KP
from benchmarks.timing import best_seconds
from quadsim_jax.config import ANGLE_INDEX, RATE_INDEX, EnvConfig, make_params


class PaperStyleEnv:
    """QuadSim as the paper-era code ran it: float64 numpy state, one `solve_ivp` call per env step."""

    def __init__(self, nonlinear: bool = True, vectorized: bool = True, seed: int = 0):
        config, params = EnvConfig(nonlinear=nonlinear), make_params()
        self.nonlinear, self.vectorized = nonlinear, vectorized
        self.dt, self.max_step = config.dt, 1.0 / config.sim_freq
        self.steps_per_episode = config.episode_steps
        self.inertia = np.asarray(params.inertia, np.float64)
        self.u_max = np.asarray(params.u_limit, np.float64)
        self.q = np.diag(np.asarray(params.q_matrix_diag, np.float64))
        self.r = np.diag(np.asarray(params.r_matrix_diag, np.float64))
        self.normaliser = float(params.cost_normaliser)
        self.soft = np.asarray(params.soft_rate_limit, np.float64)
        self.x0 = np.asarray(params.initial_state, np.float64)
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> np.ndarray:
        """Initial state and a reference drawn uniformly on the three angles."""
        self.x, self.t = self.x0.copy(), 0
        self.reference = np.zeros(6)
        self.reference[list(ANGLE_INDEX)] = self.rng.uniform(-np.pi, np.pi, 3)
        return self._wrap(self.reference - self.x)

    def xdot(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The paper's Euler equations (or the linear model) in numpy for a (6,) state."""
        p, q, r = x[1], x[3], x[5]
        acc = self._rate_derivatives(p, q, r, u)
        return np.array([p, acc[0], q, acc[1], r, acc[2]])

    def xdot_columns(self, t: float, x: np.ndarray, u1: float, u2: float, u3: float) -> np.ndarray:
        """The same field over the columns of a (6, k) state, as the original writes it for `vectorized=True`."""
        u = np.array([[u1, u2, u3]] * x.shape[1]).T
        p, q, r = x[1, :], x[3, :], x[5, :]
        acc = self._rate_derivatives(p, q, r, u)
        return np.array([p, acc[0], q, acc[1], r, acc[2]])

    def _rate_derivatives(self, p, q, r, u) -> tuple:
        """(pdot, qdot, rdot) from rates and torques `u[0..2]`, scalars or columns alike."""
        ixx, iyy, izz = self.inertia
        if not self.nonlinear:
            return u[0] / ixx, u[1] / iyy, u[2] / izz
        return (
            ((iyy - izz) * q * r + u[0]) / ixx,
            ((izz - ixx) * p * r + u[1]) / iyy,
            ((ixx - iyy) * p * q + u[2]) / izz,
        )

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        """One 50 Hz step: obs, reward, terminated, truncated."""
        u = np.clip(action, -1.0, 1.0) * self.u_max
        if self.vectorized:
            field, args = self.xdot_columns, tuple(u)
        else:
            field, args = self.xdot, (u,)
        sol = solve_ivp(
            field, (0.0, self.dt), self.x, method="RK45", max_step=self.max_step, args=args, vectorized=self.vectorized
        )
        self.x = self._wrap(sol.y[:, -1])
        self.t += 1
        e = self._wrap(self.reference - self.x)
        reward = -float(e @ self.q @ e + u @ self.r @ u) / self.normaliser
        terminated = bool(np.any(np.abs(self.x[list(RATE_INDEX)]) > self.soft))
        return e, reward, terminated, self.t >= self.steps_per_episode

    @staticmethod
    def _wrap(v: np.ndarray) -> np.ndarray:
        v = np.array(v, dtype=np.float64)
        v[list(ANGLE_INDEX)] = np.mod(v[list(ANGLE_INDEX)] + np.pi, 2 * np.pi) - np.pi
        return v


def pd_action(obs: np.ndarray) -> np.ndarray:
    """The benchmarks' PD policy (`throughput.pd_policy`) in numpy."""
    return np.clip(KP * obs[list(ANGLE_INDEX)] + KD * obs[list(RATE_INDEX)], -1.0, 1.0)


def measure(
    num_steps: int = 500, nonlinear: bool = True, vectorized: bool = True, min_total: float = 0.3
) -> dict[str, Any]:
    """Env steps per second of the paper-style env under the PD policy, resetting at episode ends: the best
    `num_steps` run of those `timing.best_seconds` repeats (after a warm one), as for the JAX rows."""
    env = PaperStyleEnv(nonlinear=nonlinear, vectorized=vectorized)
    obs = env.reset()

    def run() -> None:
        nonlocal obs
        for _ in range(num_steps):
            obs, _, terminated, truncated = env.step(pd_action(obs))
            if terminated or truncated:
                obs = env.reset()

    seconds, reps = best_seconds(run, min_total=min_total)
    steps_per_s = num_steps / seconds
    return {
        "nonlinear": nonlinear,
        "vectorized": vectorized,
        "num_steps": num_steps,
        "reps": reps,
        "seconds": seconds,
        "steps_per_s": steps_per_s,
    }
