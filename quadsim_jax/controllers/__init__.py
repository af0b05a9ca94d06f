"""Classical attitude controllers behind the `Policy` interface, each built from an env: `CONTROLLERS[name](env)`."""

from quadsim_jax.controllers.classical import (
    LQGState,
    PIDGains,
    kalman_filter_gain,
    lqg,
    lqr,
    lqr_continuous,
    lqr_gain,
    pid,
    pid_gains,
)
from quadsim_jax.controllers.linear import LinearModel, linear_model
from quadsim_jax.controllers.mpc import MPCState, NMPCState, condense, fista_box, mpc, nmpc

CONTROLLERS = {
    "PID": pid,
    "LQR": lqr,
    "LQR-continuous": lqr_continuous,
    "LQG": lqg,
    "MPC": mpc,
    "NMPC": nmpc,
}

__all__ = [
    "CONTROLLERS",
    "LQGState",
    "LinearModel",
    "MPCState",
    "NMPCState",
    "PIDGains",
    "condense",
    "fista_box",
    "kalman_filter_gain",
    "linear_model",
    "lqg",
    "lqr",
    "lqr_continuous",
    "lqr_gain",
    "mpc",
    "nmpc",
    "pid",
    "pid_gains",
]
