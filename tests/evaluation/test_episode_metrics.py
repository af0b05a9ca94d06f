"""Three-axis episode metrics, settling after a re-entry, and diverged episodes reported as such."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax import evaluation, stateless
from quadsim_jax.evaluation import metrics
from tests.evaluation.synthetic import DT, TAUS, synthetic


def test_three_axes_have_their_own_rise_times_and_the_plain_names_their_mean():
    m = metrics.episode_metrics(synthetic(), computation_time=0.5)
    for name, tau in TAUS.items():
        # First-order lag: t90 - t10 = tau ln 9, settling into 2 % at tau ln 50.
        assert float(m[f"rise_time_{name}"]) == pytest.approx(math.log(9.0) * tau, abs=0.02 * DT)
        assert float(m[f"settling_time_{name}"]) == pytest.approx(math.log(50.0) * tau, abs=0.05 * DT)
        assert bool(m[f"rose_{name}"]) and bool(m[f"settled_{name}"])
    assert float(m["rise_time"]) == pytest.approx(math.log(9.0) * 0.7 / 3, abs=0.02 * DT)
    assert float(m["settling_time"]) == pytest.approx(math.log(50.0) * 0.7 / 3, abs=0.05 * DT)
    assert bool(m["rose"]) and bool(m["settled"]) and not bool(m["terminated"])
    assert float(m["total_reward"]) == pytest.approx(-0.01 * 250)
    assert float(m["computation_time"]) == pytest.approx(0.5)


def test_one_axis_not_settled_makes_the_episode_not_settled():
    traj = synthetic()
    slow = np.asarray(traj.x).copy()
    slow[:, 4] = 0.5  # psi stuck halfway: never reaches 90 % nor the band
    m = metrics.episode_metrics(traj.replace(x=jnp.asarray(slow)))
    assert bool(m["rose_phi"]) and bool(m["settled_theta"])
    assert not bool(m["rose_psi"]) and not bool(m["settled_psi"])
    assert not bool(m["rose"]) and not bool(m["settled"])
    # A censored psi counts as the duration, 5 s, in the mean.
    assert float(m["rise_time"]) == pytest.approx((math.log(9.0) * 0.3 + 5.0) / 3, abs=0.02 * DT)


def test_settling_time_is_the_last_entry_into_the_band():
    t = np.arange(10) * 0.1
    # In the band at 0.2 s, out at 0.4 s (5 % > 2 %), back for good by 0.5 s.
    y = np.array([0.0, 0.5, 0.99, 1.0, 1.05, 1.0, 1.0, 1.0, 1.0, 1.0])
    m = metrics.step_metrics(t, y, 1.0, angle=False)
    # Distance falls from 0.05 at 0.4 s to 0 at 0.5 s; the 0.02 level is 60 % of the way: 0.46 s.
    assert float(m["settling_time"]) == pytest.approx(0.46, abs=1e-6)
    assert bool(m["settled"])
    first_entry = 0.1 + (0.5 - 0.02) / (0.5 - 0.01) * 0.1
    assert abs(float(m["settling_time"]) - first_entry) > 0.2


def test_terminated_episode_has_nan_signal_metrics_and_false_flags():
    m = metrics.episode_metrics(synthetic(terminate_at=100))
    assert bool(m["terminated"])
    for name in [*metrics.SIGNAL_METRICS, *(f"{k}_{a}" for k in metrics.SIGNAL_METRICS for a in metrics.AXES)]:
        assert math.isnan(float(m[name])), name
    assert not any(bool(m[f"{f}{s}"]) for f in ("rose", "settled") for s in ("", "_phi", "_theta", "_psi"))
    assert float(m["total_reward"]) == pytest.approx(-0.01 * 101)


def test_partly_terminated_batch_averages_the_others_and_counts_the_terminated():
    batch = jax.tree.map(lambda a, b: jnp.stack([a, b]), synthetic(), synthetic(terminate_at=10))
    values = {k: np.asarray(v) for k, v in metrics.episode_metrics(batch).items()}
    summary = evaluation.summarize(values)
    assert summary["rise_time_phi"][:3:2] == (pytest.approx(math.log(9.0) * 0.1, abs=0.02 * DT), 1)
    assert summary["terminated_fraction"][0] == 0.5
    assert summary["rose_phi_fraction"][0] == 0.5
    results = {"lag": {"linear-deterministic": evaluation.EvalResult(batch, values, summary)}}
    table = evaluation.markdown(results)
    assert "diverged |" not in table
    assert f"| rise time (s) | {summary['rise_time'][0]:.4g} |" in table
    assert "| terminated fraction | 0.5 ± " in table


@pytest.fixture(scope="module")
def saturated():
    """Full positive roll torque: phidot = U1 / Ixx t = 59.0 t exceeds a 5 rad/s soft limit after 0.085 s."""
    policy = stateless(lambda obs: jnp.array([1.0, 0.0, 0.0]))
    zero = stateless(lambda obs: jnp.zeros(3))
    kwargs = {"t_end": 0.4, "soft_rate_limit": (5.0, 35.0, 35.0)}
    return {
        name: evaluation.evaluate(p, variants=("linear-deterministic",), env_kwargs=kwargs, timing_repeats=1)
        for name, p in (("saturated", policy), ("zero", zero))
    }


def test_saturating_policy_is_reported_diverged(saturated):
    result = saturated["saturated"]["linear-deterministic"]
    terminated = np.asarray(result.trajectory.terminated)
    # First sample with 59.0 t > 5: t = 0.1 s, step 5 (index 4).
    assert int(np.argmax(terminated)) == 4 and bool(result.metrics["terminated"])
    assert all(math.isnan(float(result.metrics[k])) for k in ("rise_time", "overshoot", "overshoot_phi"))
    assert result.summary["overshoot"][2] == 0
    table = evaluation.markdown(saturated)
    assert "| overshoot (%) | diverged | 0 |" in table
    assert "| φ (roll): rise time (s) | diverged | 0.4 |" in table
    assert "| terminated fraction | 1 | 0 |" in table
