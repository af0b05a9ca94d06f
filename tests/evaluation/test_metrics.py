"""Step-response metrics against closed-form responses of first- and second-order systems."""

import math

import numpy as np
import pytest

from quadsim_jax.evaluation import metrics

DT = 0.02  # the env's control period at 50 Hz
T = np.arange(251) * DT  # 5 s


def _first_order(tau, y0=0.0, step=1.0):
    return y0 + step * (1.0 - np.exp(-T / tau))


def _second_order(zeta, wn):
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * T))


@pytest.mark.parametrize("tau", [0.1, 0.3, 0.8])
@pytest.mark.parametrize("y0,step", [(0.0, 1.0), (0.5, -2.0), (np.pi / 4, 1.0 - np.pi / 4)])
def test_first_order_lag_rise_and_settling(tau, y0, step):
    m = metrics.step_metrics(T, _first_order(tau, y0, step), y0 + step, angle=False)
    # Linear interpolation between samples errs by O(dt^2 / tau); 2 % of a sample period is ample.
    assert float(m["rise_time"]) == pytest.approx(math.log(9.0) * tau, abs=0.02 * DT)
    assert float(m["settling_time"]) == pytest.approx(math.log(50.0) * tau, abs=0.05 * DT)
    assert float(m["overshoot"]) == pytest.approx(0.0, abs=1e-3)
    assert bool(m["rose"]) and bool(m["settled"])


@pytest.mark.parametrize("zeta,wn", [(0.2, 8.0), (0.4, 5.0), (0.6, 10.0)])
def test_second_order_overshoot_and_peak_time(zeta, wn):
    y = _second_order(zeta, wn)
    m = metrics.step_metrics(T, y, 1.0, angle=False)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    wd = wn * math.sqrt(1.0 - zeta**2)
    # The sampled peak misses the true one by at most half a period: y'' * (dt/2)^2 / 2 with |y''| <= wn^2.
    assert float(m["overshoot"]) == pytest.approx(expected, abs=100.0 * wn**2 * DT**2 / 8 + 1e-3)
    assert float(m["peak_time"]) == pytest.approx(math.pi / wd, abs=DT / 2 + 1e-6)


def test_step_down_mirrors_step_up():
    up = metrics.step_metrics(T, _second_order(0.3, 6.0), 1.0, angle=False)
    down = metrics.step_metrics(T, 2.0 - 3.0 * _second_order(0.3, 6.0), -1.0, angle=False)
    for name in ("rise_time", "settling_time", "overshoot", "peak_time"):
        assert float(down[name]) == pytest.approx(float(up[name]), rel=1e-4, abs=1e-5)


def test_angle_step_across_pi_goes_the_short_way():
    tau, y0, step = 0.25, 3.0, 2.0 * np.pi - 6.0  # from 3 rad to -3 rad through +pi
    wrapped = np.mod(_first_order(tau, y0, step) + np.pi, 2.0 * np.pi) - np.pi
    m = metrics.step_metrics(T, wrapped, -3.0, angle=True)
    assert float(m["rise_time"]) == pytest.approx(math.log(9.0) * tau, abs=0.02 * DT)
    assert float(m["steady_state_error"]) == pytest.approx(0.0, abs=1e-6)


def test_steady_state_offset():
    y = _first_order(0.1, 0.0, 0.8)  # settles at 0.8 towards a reference of 1
    m = metrics.step_metrics(T, y, 1.0, angle=False)
    assert float(m["steady_state_error"]) == pytest.approx(0.2, abs=1e-6)
    assert not bool(m["settled"])
    assert float(m["settling_time"]) == pytest.approx(T[-1])


def test_never_rises_and_never_settles_are_censored():
    flat = np.zeros_like(T)
    m = metrics.step_metrics(T, flat, 1.0, angle=False)
    assert not bool(m["rose"]) and not bool(m["settled"])
    assert float(m["rise_time"]) == pytest.approx(T[-1])
    assert float(m["settling_time"]) == pytest.approx(T[-1])
    assert float(m["steady_state_error"]) == pytest.approx(1.0)
    oscillating = 1.0 - np.cos(3.0 * T)  # undamped: overshoot 100 %, never settles
    m = metrics.step_metrics(T, oscillating, 1.0, angle=False)
    assert bool(m["rose"]) and not bool(m["settled"])
    assert float(m["overshoot"]) == pytest.approx(100.0, abs=0.1)


def test_zero_step_is_undefined_not_a_crash():
    m = metrics.step_metrics(T, np.full_like(T, 0.3), 0.3, angle=False)
    for name in ("rise_time", "settling_time", "overshoot", "peak_time"):
        assert math.isnan(float(m[name]))
    assert not bool(m["rose"])


def test_batches_over_leading_axes():
    taus = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    y = 1.0 - np.exp(-T / taus[..., None])
    m = metrics.step_metrics(T, y, np.ones(taus.shape), angle=False)
    assert m["rise_time"].shape == taus.shape
    np.testing.assert_allclose(np.asarray(m["rise_time"]), math.log(9.0) * taus, atol=0.02 * DT)


def test_bad_steady_fraction_raises():
    with pytest.raises(ValueError, match="steady_fraction"):
        metrics.step_metrics(T, T, 1.0, steady_fraction=0.0)
