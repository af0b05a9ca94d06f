"""PID, LQR and LQG attitude controllers as `Policy`s built from an env: jittable and vmappable.

Each sees only the observation (the wrapped error `reference - x_measured`) and returns a normalised action,
clipped to [-1, 1] as the env would clip it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import dynamics
from quadsim_jax.config import ANGLE_INDEX, RATE_INDEX
from quadsim_jax.controllers.linear import clqr, dlqr, kalman_gain, linear_model
from quadsim_jax.env import QuadSimEnv
from quadsim_jax.rollout import Policy

# PID gains in angular-acceleration units (they are multiplied by each axis's inertia): three closed-loop poles
# of the double integrator at -PID_POLE rad/s, i.e. kp = 3 w^2 (1/s^2), ki = w^3 (1/s^3), kd = 3 w (1/s).
PID_POLE = 5.0


class PIDGains(NamedTuple):
    """Per-axis gains on the angle error (kp), its integral (ki) and the measured rate (kd), in N m units."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray


def pid_gains(env: QuadSimEnv, pole: float = PID_POLE) -> PIDGains:
    """Gains placing a triple pole at `-pole` rad/s on each axis's linear double integrator."""
    if not pole > 0:
        raise ValueError(f"pole must be a positive rate in rad/s; got {pole!r}")
    inertia = np.asarray(env.params.inertia, np.float64)
    return PIDGains(kp=3.0 * pole**2 * inertia, ki=pole**3 * inertia, kd=3.0 * pole * inertia)


def pid(env: QuadSimEnv, gains: PIDGains | None = None) -> Policy:
    """Per-axis PID with derivative on the measurement and conditional-integration anti-windup.

    `u = kp e + ki I + kd e_rate`, where `e_rate = -measured rate` (the derivative of the measurement, so a
    reference step gives no derivative kick), and `I` integrates `e` except while the command is saturated
    and `e` would push it further (clamping anti-windup).
    """
    gains = pid_gains(env) if gains is None else gains
    dtype = env.params.mass.dtype
    kp, ki, kd = (jnp.asarray(g, dtype) for g in gains)
    u_limit = jnp.asarray(env.params.u_limit, dtype)
    dt = env.config.dt
    angles, rates = np.array(ANGLE_INDEX), np.array(RATE_INDEX)

    def init(key):
        return jnp.zeros(3, dtype)

    def apply(integral, obs):
        error, error_rate = obs[angles], obs[rates]
        candidate = integral + error * dt
        unsaturated = (kp * error + ki * candidate + kd * error_rate) / u_limit
        winding = (jnp.abs(unsaturated) > 1.0) & (jnp.sign(unsaturated) == jnp.sign(error))
        integral = jnp.where(winding, integral, candidate)
        action = (kp * error + ki * integral + kd * error_rate) / u_limit
        return jnp.clip(action, -1.0, 1.0), integral

    return Policy(init=init, apply=apply)


def lqr_gain(env: QuadSimEnv, discrete: bool = True) -> np.ndarray:
    """(3, 6) LQR gain in action units from the env's linear model and its own Q and R."""
    model = linear_model(env)
    if discrete:
        return dlqr(model.ad, model.bd, model.q, model.r)[0]
    return clqr(model.a, model.b, model.q, model.r)[0]


def lqr(env: QuadSimEnv, discrete: bool = True) -> Policy:
    """`a = clip(K e, -1, 1)`: discrete LQR (ZOH model, per-step cost) or continuous LQR (CARE) applied sampled."""
    gain = jnp.asarray(lqr_gain(env, discrete), env.params.mass.dtype)
    return _linear_feedback(gain)


def lqr_continuous(env: QuadSimEnv) -> Policy:
    """Continuous-time LQR (CARE on A, B, Q, R) applied at the control rate."""
    return lqr(env, discrete=False)


def _linear_feedback(gain):
    return Policy(init=lambda key: (), apply=lambda state, obs: (jnp.clip(gain @ obs, -1.0, 1.0), state))


class LQGState(NamedTuple):
    """Kalman filter state in error coordinates `e = reference - x`."""

    prediction: jax.Array  # (6,) prior estimate of the error at the next observation
    estimate: jax.Array  # (6,) posterior estimate at the last observation
    started: jax.Array  # () bool: whether a prediction exists yet


def kalman_filter_gain(env: QuadSimEnv) -> np.ndarray:
    """(6, 6) steady-state Kalman gain for the noise the env actually has.

    A deterministic variant measures the state exactly, whatever its (unused) noise parameters say: the gain is
    the identity, the limit of vanishing measurement noise, so the estimate is the measurement and LQG is LQR.
    """
    if not env.config.stochastic:
        return np.eye(6)
    params = env.params
    measurement_var = np.asarray(params.measurement_noise_var, np.float64)
    if not np.all(measurement_var > 0):
        raise ValueError(f"measurement_noise_var must be > 0 on every entry for LQG; got {measurement_var}")
    model = linear_model(env)
    process = model.gd @ np.diag(np.asarray(params.process_noise_var, np.float64)) @ model.gd.T
    return kalman_gain(model.ad, process, np.diag(measurement_var))[0]


def lqg(env: QuadSimEnv) -> Policy:
    """Discrete LQR on a steady-state Kalman estimate of the error, covariances from the noise the env has.

    The error obeys `e' = Ad e - Bd a - Gd w` (rate references are 0), the measurement is `e - v`; the
    innovation and estimate are wrapped on angles. The first observation initialises the estimate. The noise
    means are taken as zero (the paper's setting).
    """
    model = linear_model(env)
    dtype = env.params.mass.dtype
    gain = jnp.asarray(dlqr(model.ad, model.bd, model.q, model.r)[0], dtype)
    filter_gain = jnp.asarray(kalman_filter_gain(env), dtype)
    ad, bd = jnp.asarray(model.ad, dtype), jnp.asarray(model.bd, dtype)

    def init(key):
        zeros = jnp.zeros(6, dtype)
        return LQGState(zeros, zeros, jnp.zeros((), bool))

    def apply(state, obs):
        innovation = dynamics.wrap_angles(obs - state.prediction)
        updated = dynamics.wrap_angles(state.prediction + filter_gain @ innovation)
        estimate = jnp.where(state.started, updated, obs)
        action = jnp.clip(gain @ estimate, -1.0, 1.0)
        prediction = dynamics.wrap_angles(ad @ estimate - bd @ action)
        return action, LQGState(prediction, estimate, jnp.ones((), bool))

    return Policy(init=init, apply=apply)
