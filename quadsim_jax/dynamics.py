"""QuadSim's rotational dynamics: vector fields, state-space matrices, rotation matrix and motor mixing.

State `x = [phi, phidot, theta, thetadot, psi, psidot]` (rad, rad/s); input `u = [U1, U2, U3]` (N m).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax.config import ANGLE_INDEX, EnvParams

Attitude = tuple[jax.Array, jax.Array]  # (angles (..., 3) [phi, theta, psi], rates (..., 3) [phidot, thetadot, psidot])
Axes = tuple[jax.Array, jax.Array, jax.Array]  # one array per axis: roll, pitch, yaw


def euler_rate_derivatives(rates: Axes, torque: Axes, inertia: Axes, nonlinear: bool = True) -> Axes:
    """Rate derivatives axis by axis: Euler's equations (rates taken as body rates), or `u / I` linearised at hover.

    Every quantity is one array per axis, so a batch computes elementwise, with no gather across axes.
    """
    if not nonlinear:
        return tuple(u / i for u, i in zip(torque, inertia))
    (p, q, r), (ixx, iyy, izz) = rates, inertia
    gyroscopic = ((iyy - izz) * q * r, (izz - ixx) * p * r, (ixx - iyy) * p * q)
    return tuple((g + u) / i for g, u, i in zip(gyroscopic, torque, inertia))


def axes(v: jax.Array) -> Axes:
    """The three entries of a (..., 3) array along its last axis."""
    return v[..., 0], v[..., 1], v[..., 2]


def angular_acceleration(rates: jax.Array, torque: jax.Array, params: EnvParams, nonlinear: bool = True) -> jax.Array:
    """(..., 3) rate derivatives of (..., 3) rates and torques (`euler_rate_derivatives` on arrays)."""
    accel = euler_rate_derivatives(axes(rates), axes(torque), axes(params.inertia), nonlinear)
    return jnp.stack(accel, axis=-1)


def attitude_field(nonlinear: bool):
    """The model's vector field `f((angles, rates), u, params) -> (angle rates, rate derivatives)`."""

    def field(z: Attitude, u: jax.Array, params: EnvParams) -> Attitude:
        _, rates = z
        return rates, angular_acceleration(rates, u, params, nonlinear)

    return field


def split(x: jax.Array) -> Attitude:
    """Splits a (..., 6) state into (angles, rates), each (..., 3)."""
    return x[..., 0::2], x[..., 1::2]


def join(z: Attitude) -> jax.Array:
    """Interleaves (angles, rates) back into a (..., 6) state [phi, phidot, theta, thetadot, psi, psidot]."""
    angles, rates = z
    return jnp.stack([angles, rates], axis=-1).reshape(*angles.shape[:-1], 6)


def nonlinear_field(x: jax.Array, u: jax.Array, params: EnvParams) -> jax.Array:
    """(6,) xdot of the nonlinear model for a (6,) state."""
    return join(attitude_field(True)(split(x), u, params))


def linear_field(x: jax.Array, u: jax.Array, params: EnvParams) -> jax.Array:
    """(6,) xdot of the linear model for a (6,) state."""
    return join(attitude_field(False)(split(x), u, params))


def state_space(params: EnvParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time (A, B, C, D) of the linear model as float64 numpy arrays."""
    inertia = np.asarray(params.inertia, dtype=np.float64)
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    b = np.zeros((6, 3))
    b[1, 0], b[3, 1], b[5, 2] = 1.0 / inertia
    return a, b, np.eye(6), np.zeros((6, 3))


def rotation_matrix(phi: jax.Array, theta: jax.Array, psi: jax.Array) -> jax.Array:
    """(3, 3) body-to-earth rotation (ZYX Euler angles, NED), paper section II.A."""
    cf, sf = jnp.cos(phi), jnp.sin(phi)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    return jnp.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def rotor_speeds_squared(u: jax.Array, params: EnvParams) -> jax.Array:
    """(4,) squared rotor speeds that realise torques `u` at hover thrust m g (X frame)."""
    db = params.arm * params.thrust_coeff
    hover = params.mass * params.gravity / (4.0 * params.thrust_coeff)
    yaw = u[2] / (4.0 * params.drag_coeff)
    return jnp.stack(
        [
            hover + yaw + u[1] / (2.0 * db),
            hover - yaw - u[0] / (2.0 * db),
            hover + yaw - u[1] / (2.0 * db),
            hover - yaw + u[0] / (2.0 * db),
        ]
    )


def torques_from_rotor_speeds_squared(w2: jax.Array, params: EnvParams) -> jax.Array:
    """(3,) torques [U1, U2, U3] produced by squared rotor speeds `w2`."""
    db = params.arm * params.thrust_coeff
    return jnp.stack(
        [
            db * (w2[3] - w2[1]),
            db * (w2[0] - w2[2]),
            params.drag_coeff * (w2[0] + w2[2] - w2[1] - w2[3]),
        ]
    )


def saturate_at_motors(u: jax.Array, params: EnvParams) -> jax.Array:
    """Torques realised when each rotor speed is clipped to [0, w_max]."""
    w2 = jnp.clip(rotor_speeds_squared(u, params), 0.0, params.w_max**2)
    return torques_from_rotor_speeds_squared(w2, params)


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Wraps angles to [-pi, pi) with a floor (vectorises, unlike the fmod behind jnp.mod).

    Every finite input lands in [-pi, pi) of its dtype (pi rounded to that dtype); non-finite inputs give NaN.
    The floor formula's rounding can leave the interval by a few ulps next to odd multiples of pi, and by far
    once |angle| is so large (~1e8 in float32, ~1e16 in float64) that its float spacing exceeds a turn; such
    results are folded once more and clamped, so they stay in range although a float that coarse carries no
    phase. Results the floor formula already puts inside are kept bit for bit.
    """
    shifted = angle + np.pi
    wrapped = shifted - (2.0 * np.pi) * jnp.floor(shifted * (0.5 / np.pi)) - np.pi
    pi = jnp.asarray(np.pi, wrapped.dtype)
    inside = (wrapped >= -pi) & (wrapped < pi)
    folded = wrapped - (2.0 * np.pi) * jnp.floor((wrapped + np.pi) * (0.5 / np.pi))
    folded = jnp.clip(folded, -pi, jnp.nextafter(pi, jnp.zeros_like(pi)))
    return jnp.where(inside, wrapped, folded)


def wrap_angles(x: jax.Array) -> jax.Array:
    """Wraps the angle entries (0, 2, 4) of a (..., 6) state or error to [-pi, pi)."""
    is_angle = np.isin(np.arange(6), ANGLE_INDEX)
    return jnp.where(is_angle, wrap_angle(x), x)


def rotational_energy(x: jax.Array, params: EnvParams) -> jax.Array:
    """Kinetic energy 1/2 sum I_i w_i^2 of a (..., 6) state."""
    rates = jnp.stack([x[..., 1], x[..., 3], x[..., 5]], axis=-1)
    return 0.5 * jnp.sum(params.inertia * rates**2, axis=-1)


def angular_momentum_squared(x: jax.Array, params: EnvParams) -> jax.Array:
    """Squared norm sum (I_i w_i)^2 of the body angular momentum of a (..., 6) state."""
    rates = jnp.stack([x[..., 1], x[..., 3], x[..., 5]], axis=-1)
    return jnp.sum((params.inertia * rates) ** 2, axis=-1)
