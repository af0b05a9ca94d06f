"""The tracking task's rules as pure functions of one env's arrays: the wrapped error, its observation, the quadratic
reward, the soft-limit termination and the action's sanitising."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax import dynamics
from quadsim_jax.config import EnvParams


def wrap_state_angles(x: jax.Array) -> jax.Array:
    """`x` (..., 6) with angle entries outside [-pi, pi) wrapped into it; entries already inside keep their bits."""
    inside = (x >= -np.pi) & (x < np.pi)
    return jnp.where(inside, x, dynamics.wrap_angles(x))


def check_action(action: jax.Array, size: int) -> jax.Array:
    """One env's action as an array of shape (size,); its shape is static, so a wrong one fails here, when traced."""
    action = jnp.asarray(action)
    if action.shape != (size,):
        raise ValueError(
            f"action must have shape ({size},), one env's command in [-1, 1]^{size}; got an action of "
            f"shape {action.shape}. A batch steps through jax.vmap(env.step) over a leading axis; nothing is broadcast."
        )
    if not (jnp.issubdtype(action.dtype, jnp.floating) or jnp.issubdtype(action.dtype, jnp.integer)):
        raise TypeError(f"action must hold real numbers (a float or int dtype); got dtype {action.dtype}")
    return action


def sanitize_action(action: jax.Array) -> jax.Array:
    """Clips an action to [-1, 1]^3 and replaces non-finite entries by 0."""
    action = jnp.asarray(action)
    return jnp.where(jnp.isfinite(action), jnp.clip(action, -1.0, 1.0), 0.0)


def tracking_error(reference: jax.Array, x: jax.Array) -> jax.Array:
    """`reference - x` with angle errors wrapped to [-pi, pi)."""
    return dynamics.wrap_angles(reference - x)


def observation(error: jax.Array, params: EnvParams, scale: str) -> jax.Array:
    """The observation of an error (6,): itself for `scale` "none"; for "limits", angles over pi, rates over
    `soft_rate_limit`."""
    if scale == "none":
        return error
    angles, rates = dynamics.split(error)
    return dynamics.join((angles / np.pi, rates / params.soft_rate_limit))


def reward(error: jax.Array, torque: jax.Array, params: EnvParams) -> jax.Array:
    """Negative normalised quadratic cost of a tracking error (6,) and a torque (3,)."""
    cost = jnp.sum(params.q_matrix_diag * error**2) + jnp.sum(params.r_matrix_diag * torque**2)
    return -cost / params.cost_normaliser


def exceeds_soft_limits(x: jax.Array, params: EnvParams) -> jax.Array:
    """Whether any rate of `x` is beyond its soft limit."""
    return jnp.any(jnp.abs(dynamics.split(x)[1]) > params.soft_rate_limit)
