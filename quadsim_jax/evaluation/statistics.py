"""Statistics for comparing few training runs: Student-t and bootstrap intervals, the interquartile mean, and
the probability of improvement (after Agarwal et al. 2021, "Deep RL at the Edge of the Statistical Precipice",
the rliable recommendations for few-run RL).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy import special

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 2000


def _sample(values) -> np.ndarray:
    array = np.asarray(values, np.float64).reshape(-1)
    return array[np.isfinite(array)]


def mean_ci(values, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its Student-t interval (NaN bounds for fewer than two finite values)."""
    sample = _sample(values)
    if sample.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(sample.mean())
    if sample.size < 2:
        return mean, math.nan, math.nan
    quantile = special.stdtrit(sample.size - 1, 0.5 + confidence / 2)  # Student t's, as scipy.stats.t.ppf
    half = float(quantile * sample.std(ddof=1) / math.sqrt(sample.size))
    return mean, mean - half, mean + half


def iqm(values, axis: int | None = None) -> float | np.ndarray:
    """The interquartile mean: the mean of the middle 50 % (scipy's `trim_mean` with 25 % cut at each end).

    With `axis=None` over the finite values of `values`; with an axis, along it (every value taken as is)."""
    from scipy import stats  # here, not at the top: importing scipy.stats slows every trainer's start

    if axis is not None:
        return stats.trim_mean(np.asarray(values, np.float64), 0.25, axis=axis)
    sample = _sample(values)
    return float(stats.trim_mean(sample, 0.25)) if sample.size else math.nan


def bootstrap_ci(
    values,
    statistic: Callable[..., np.ndarray],
    seed: int = 0,
    confidence: float = CONFIDENCE,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` over resamples of `values` (NumPy generator `seed`).

    `statistic(array, axis=-1)` reduces every resample (a row of the (resamples, n) array) at once, as `np.mean`
    and `iqm` do."""
    sample = _sample(values)
    if sample.size < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, sample.size, size=(resamples, sample.size))
    return _percentile_interval(statistic(sample[draws], axis=-1), confidence)


def _percentile_interval(estimates: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = (1 - confidence) / 2
    return float(np.quantile(estimates, tail)), float(np.quantile(estimates, 1 - tail))


TIE = 1e-6  # |difference| counted as a tie whatever the scale
# ... and relative to the baseline's magnitude: the float32 rounding of an episode's total reward, not a result. LQR
# and linear MPC (the same control law on noise-free variants) differ by at most 2.1e-6 relative there, per episode.
TIE_RELATIVE = 1e-5


def probability_of_improvement(scores, baseline) -> float:
    """P(score > baseline) + P(score ~ baseline) / 2 over paired entries (the same episodes for both); pairs within
    `TIE` or `TIE_RELATIVE` x |baseline| of each other count as ties."""
    difference, tie = _paired_difference(scores, baseline)
    return float(_improvement(difference, tie, axis=None))


def _paired_difference(scores, baseline) -> tuple[np.ndarray, np.ndarray]:
    """`scores - baseline` and the tie tolerance of each pair."""
    scores, baseline = np.asarray(scores, np.float64), np.asarray(baseline, np.float64)
    if scores.shape != baseline.shape:
        raise ValueError(f"scores and baseline must be paired (same shape); got {scores.shape}, {baseline.shape}")
    return scores - baseline, np.maximum(TIE, TIE_RELATIVE * np.abs(baseline))


def _improvement(difference: np.ndarray, tie: np.ndarray, axis: int | None) -> np.ndarray:
    return np.mean(difference > tie, axis=axis) + 0.5 * np.mean(np.abs(difference) <= tie, axis=axis)


def paired_bootstrap_ci(
    scores, baseline, seed: int = 0, confidence: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES
) -> tuple[float, float]:
    """Percentile bootstrap interval of `probability_of_improvement`, resampling the pairs together."""
    difference, tie = _paired_difference(np.ravel(scores), np.ravel(baseline))
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, difference.size, size=(resamples, difference.size))
    return _percentile_interval(_improvement(difference[draws], tie[draws], axis=-1), confidence)


def summary(values, seed: int = 0, bounds: tuple[float, float] = (-math.inf, math.inf)) -> dict:
    """`{"values", "mean", "ci95", "iqm", "iqm_ci95"}` of per-run values (t interval; IQM with a bootstrap one).

    `bounds` is where the values can lie (e.g. `(0, inf)` for a time): the intervals are clipped to it, as the mean
    lies there too; a t interval of few runs would otherwise reach values no run can have."""
    sample = _sample(values)
    mean, low, high = mean_ci(sample)
    return {
        "values": np.asarray(values, np.float64).reshape(-1).tolist(),
        "mean": mean,
        "ci95": _clip([low, high], bounds),
        "iqm": iqm(sample),
        "iqm_ci95": _clip(list(bootstrap_ci(sample, iqm, seed)), bounds),
    }


def _clip(interval: list[float], bounds: tuple[float, float]) -> list[float]:
    return [x if math.isnan(x) else min(max(x, bounds[0]), bounds[1]) for x in interval]
