"""A hand-made `Trajectory`: first-order lags on the three axes of the paper's step test."""

import jax.numpy as jnp
import numpy as np

from quadsim_jax.rollout import Trajectory

DT = 0.02
T = np.arange(251) * DT
TAUS = {"phi": 0.1, "theta": 0.2, "psi": 0.4}
X0 = np.array([np.pi / 4, 0, 0, 0, 0, 0])
REF = np.array([1.0, 0, 1.0, 0, 1.0, 0])


def synthetic(terminate_at: int | None = None) -> Trajectory:
    """First-order lags from the paper's x0 to its reference, time constant TAUS per axis."""
    x = np.zeros((T.size, 6))
    for tau, entry in zip(TAUS.values(), (0, 2, 4)):
        step = REF[entry] - X0[entry]
        x[:, entry] = X0[entry] + step * (1.0 - np.exp(-T / tau))
        x[:, entry + 1] = step / tau * np.exp(-T / tau)
    terminated = np.zeros(T.size - 1, bool)
    if terminate_at is not None:
        terminated[terminate_at:] = True
    steps = T.size - 1
    return Trajectory(
        time=jnp.asarray(T),
        x=jnp.asarray(x),
        x_measured=jnp.asarray(x),
        reference=jnp.asarray(np.tile(REF, (T.size, 1))),
        obs=jnp.asarray(REF - x),
        action=jnp.zeros((steps, 3)),
        torque=jnp.zeros((steps, 3)),
        reward=jnp.full((steps,), -0.01),
        terminated=jnp.asarray(terminated),
        truncated=jnp.zeros(steps, bool),
    )
