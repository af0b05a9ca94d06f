"""Step-response metrics, vectorised over any leading batch axes of sampled responses.

For a response `y` sampled at times `t` (last axis) tracking a constant reference `r`, let `y0 = y[0]`
and the step `S = r - y0` (for angles, `y` is unwrapped first and `S = wrap(r - y0)`, the short way the
env's wrapped error steers). The normalised response is `s(t) = (y(t) - y0) / S`, so it starts at 0 and
the reference is 1, whatever the step's sign.

- rise time: `t90 - t10`, where `t10` is the first time `s` reaches 0.1 and `t90` the first time at or after
  it that `s` reaches 0.9; crossings are located by linear interpolation between samples.
- settling time: time from `t[0]` after which `|r - y| <= 0.02 |S|` holds to the end (the band is 2 % of the step
  around the reference, not around the final value; for angles the error is wrapped, so settling on `r + 2 pi`
  counts); the entry into the band is interpolated. It is the entry after the *last* sample outside the band,
  so a response that enters the band, leaves it and re-enters settles at the last entry: an episode counts as
  settled only if every sample from its settling time on is inside the band.
- overshoot: `100 * max(0, max_t s - 1)`, percent of the step.
- peak time: time from `t[0]` of the first maximum of `s`.
- steady-state error: `|mean(r - y)|` (wrapped for angles) over the last `steady_fraction` (10 %) of the
  samples, in units of `y`.
- total reward and computation time are not functions of one signal: `episode_metrics` adds them.

`episode_metrics` measures phi, theta and psi (state entries 0, 2, 4): `rise_time_phi`, ..., `settled_psi`,
with the plain names (`rise_time`, ...) the mean over the three axes (over those with a defined value) and
`rose` / `settled` true only where all three axes rose / settled. An episode that terminated (a rate left its
soft limit, or the state went non-finite) diverged: its signal metrics are NaN, not the numbers its runaway
state would give, and its flags are False.

Where the paper's code matched samples against 10 % and 90 % of the *final* value with a tolerance (so a start
at pi/4 towards 1 reported a rise time of 0), this measures from the initial value, interpolates crossings
and never matches by tolerance.

Responses that never reach 10 % or 90 % get `rose = False` and a rise time equal to the record's duration
`t[-1] - t[0]` (a censored value: "at least this long"); responses still outside the band at the last sample
get `settled = False` and a settling time equal to the duration. A zero step (`|S| < ZERO_STEP`) leaves
`s` undefined: rise time, settling time, overshoot and peak time are NaN and `rose`/`settled` are False.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from quadsim_jax import dynamics

RISE_LOW = 0.1
RISE_HIGH = 0.9
SETTLING_BAND = 0.02
STEADY_FRACTION = 0.1
ZERO_STEP = 1e-9

SIGNAL_METRICS = ("rise_time", "settling_time", "overshoot", "peak_time", "steady_state_error")
METRICS = ("computation_time", *SIGNAL_METRICS, "total_reward")
AXES = {"phi": 0, "theta": 2, "psi": 4}  # axis name -> its angle's state entry
SIGNAL_FLAGS = ("rose", "settled")
UNITS = {
    "computation_time": "s",
    "rise_time": "s",
    "settling_time": "s",
    "overshoot": "%",
    "peak_time": "s",
    "steady_state_error": "rad",
    "total_reward": "",
}
# Where each metric's values lie: times, overshoot and error are non-negative, and every reward is at most 0.
BOUNDS = {name: (0.0, float("inf")) for name in METRICS if name != "total_reward"} | {
    "total_reward": (-float("inf"), 0.0)
}


def step_metrics(
    t: jax.Array,
    y: jax.Array,
    reference: jax.Array,
    angle: bool = True,
    steady_fraction: float = STEADY_FRACTION,
) -> dict[str, jax.Array]:
    """Step-response metrics of `y` (..., N) at times `t` (N,) or (..., N) towards `reference` (...)."""
    if not 0.0 < steady_fraction <= 1.0:
        raise ValueError(f"steady_fraction must be in (0, 1]; got {steady_fraction!r}")
    y = jnp.asarray(y)
    t = jnp.broadcast_to(jnp.asarray(t, y.dtype), y.shape)
    reference = jnp.broadcast_to(jnp.asarray(reference, y.dtype), y.shape[:-1])
    window = max(1, int(round(steady_fraction * y.shape[-1])))
    fn = lambda ti, yi, ri: _single(ti, yi, ri, angle, window)  # noqa: E731
    for _ in range(y.ndim - 1):
        fn = jax.vmap(fn)
    return fn(t, y, reference)


def _single(t, y, reference, angle, window):
    if angle:
        y = jnp.unwrap(y)
        step = dynamics.wrap_angle(reference - y[0])
    else:
        step = reference - y[0]
    target = y[0] + step
    zero = jnp.abs(step) < ZERO_STEP
    s = (y - y[0]) / jnp.where(zero, 1.0, step)
    duration = t[-1] - t[0]

    t10, reached10 = _first_crossing(t, s, RISE_LOW, jnp.zeros((), jnp.int32))
    start90 = jnp.argmax(s >= RISE_LOW).astype(jnp.int32)
    t90, reached90 = _first_crossing(t, s, RISE_HIGH, start90)
    rose = reached10 & reached90 & ~zero
    rise_time = jnp.where(rose, t90 - t10, duration)

    error = dynamics.wrap_angle(target - y) if angle else target - y
    distance = jnp.abs(error) / jnp.where(zero, 1.0, jnp.abs(step))
    outside = distance > SETTLING_BAND
    n = s.shape[0]
    last_out = n - 1 - jnp.argmax(outside[::-1])
    settled = ~outside[-1] & ~zero
    any_out = jnp.any(outside)
    entry = _interpolate_band_entry(t, distance, last_out)
    settling_time = jnp.where(settled, jnp.where(any_out, entry - t[0], 0.0), duration)

    peak = jnp.argmax(s)
    overshoot = 100.0 * jnp.maximum(0.0, s[peak] - 1.0)
    peak_time = t[peak] - t[0]

    steady_state_error = jnp.abs(jnp.mean(error[n - window :]))

    nan = jnp.full((), jnp.nan, y.dtype)
    return {
        "rise_time": jnp.where(zero, nan, rise_time),
        "settling_time": jnp.where(zero, nan, settling_time),
        "overshoot": jnp.where(zero, nan, overshoot),
        "peak_time": jnp.where(zero, nan, peak_time),
        "steady_state_error": steady_state_error,
        "rose": rose,
        "settled": settled,
    }


def _first_crossing(t, s, level, start):
    """Interpolated first time at index >= start where s reaches level, and whether it does."""
    idx = jnp.arange(s.shape[0])
    hit = (s >= level) & (idx >= start)
    k = jnp.argmax(hit)
    reached = jnp.any(hit)
    prev = jnp.maximum(k - 1, 0)
    ds = s[k] - s[prev]
    frac = jnp.where((k > start) & (ds > 0), (level - s[prev]) / jnp.where(ds > 0, ds, 1.0), 1.0)
    time = jnp.where(k > start, t[prev] + frac * (t[k] - t[prev]), t[k])
    return time, reached


def _interpolate_band_entry(t, distance, last_out):
    """Interpolated time between samples last_out and last_out + 1 where the distance falls to the band."""
    n = distance.shape[0]
    nxt = jnp.minimum(last_out + 1, n - 1)
    d0 = distance[last_out]
    d1 = distance[nxt]
    denom = d0 - d1
    frac = jnp.clip(jnp.where(denom > 0, (d0 - SETTLING_BAND) / jnp.where(denom > 0, denom, 1.0), 1.0), 0.0, 1.0)
    return t[last_out] + frac * (t[nxt] - t[last_out])


def episode_metrics(trajectory, computation_time: float | jax.Array = jnp.nan) -> dict[str, jax.Array]:
    """Metrics of (a batch of) `quadsim_jax.Trajectory` per axis and as 3-axis means, Table-3 order first.

    `computation_time` (seconds, measured by the caller) is broadcast to the batch.
    """
    total = trajectory.total_reward
    terminated = jnp.any(trajectory.terminated, axis=-1)
    per_axis = {}
    for name, entry in AXES.items():
        out = step_metrics(trajectory.time, trajectory.x[..., entry], trajectory.reference[..., 0, entry])
        for metric in SIGNAL_METRICS:
            per_axis[f"{metric}_{name}"] = jnp.where(terminated, jnp.nan, out[metric])
        for flag in SIGNAL_FLAGS:
            per_axis[f"{flag}_{name}"] = out[flag] & ~terminated
    means = {}
    for metric in SIGNAL_METRICS:
        stacked = jnp.stack([per_axis[f"{metric}_{name}"] for name in AXES])
        means[metric] = jnp.nanmean(stacked, axis=0)
    flags = {flag: jnp.all(jnp.stack([per_axis[f"{flag}_{name}"] for name in AXES]), axis=0) for flag in SIGNAL_FLAGS}
    return {
        "computation_time": jnp.broadcast_to(jnp.asarray(computation_time, total.dtype), total.shape),
        **means,
        "total_reward": total,
        **flags,
        "terminated": terminated,
        **per_axis,
    }
