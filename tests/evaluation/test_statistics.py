"""The study's statistics against scipy, numpy and closed forms on known data."""

import math

import numpy as np
import pytest
from scipy import stats

from quadsim_jax.evaluation import statistics
from quadsim_jax.evaluation.metrics import BOUNDS


def test_mean_ci_is_scipys_t_interval():
    values = np.array([-0.958, -0.961, -0.949, -0.993, -0.974])
    mean, low, high = statistics.mean_ci(values)
    expected = stats.t.interval(0.95, 4, loc=values.mean(), scale=stats.sem(values))
    assert mean == pytest.approx(values.mean()) and (low, high) == pytest.approx(expected)


def test_t_interval_covers_the_true_mean_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    samples = rng.normal(1.5, 2.0, size=(4000, 5))
    hits = 0
    for row in samples:
        _, low, high = statistics.mean_ci(row)
        hits += low <= 1.5 <= high
    assert 0.935 <= hits / len(samples) <= 0.965


def test_iqm_is_the_25_percent_trimmed_mean():
    values = np.array([10.0, -3.0, 1.0, 2.0, 3.0, 4.0, 100.0, 5.0])
    assert statistics.iqm(values) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))
    assert statistics.iqm(values) == pytest.approx(stats.trim_mean(values, 0.25))


def test_bootstrap_interval_of_the_mean_matches_the_normal_interval_on_a_large_sample():
    sample = np.random.default_rng(1).normal(0.0, 1.0, 4000)
    low, high = statistics.bootstrap_ci(sample, np.mean, seed=3)
    half = 1.96 / np.sqrt(sample.size)
    assert low == pytest.approx(sample.mean() - half, abs=0.01) and high == pytest.approx(
        sample.mean() + half, abs=0.01
    )


def test_probability_of_improvement_counts_pairs_with_half_ties():
    scores = np.array([1.0, 2.0, 3.0, 4.0])
    baseline = np.array([0.0, 2.0, 5.0, 1.0])
    brute = sum((s > b) + 0.5 * (s == b) for s, b in zip(scores, baseline)) / 4
    assert statistics.probability_of_improvement(scores, baseline) == pytest.approx(brute) == 0.625
    assert statistics.probability_of_improvement(baseline, baseline) == 0.5
    assert statistics.probability_of_improvement(baseline + 1e-8, baseline) == 0.5  # rounding is a tie
    rewards = np.array([-4.04435, -3.9, -5.2])  # episode totals of about -4: float32 rounding moves them ~1e-6
    assert statistics.probability_of_improvement(rewards + 2e-5, rewards) == 0.5  # 5e-6 relative: a tie
    assert statistics.probability_of_improvement(rewards + 3e-4, rewards) == 1.0  # 6e-5 relative: a real win
    low, high = statistics.paired_bootstrap_ci(scores + 10, baseline)
    assert low == high == 1.0
    with pytest.raises(ValueError, match="paired"):
        statistics.probability_of_improvement(scores, baseline[:3])


def test_bootstrap_intervals_equal_a_loop_over_resamples():
    sample = np.random.default_rng(2).normal(-1.0, 0.1, 40)
    draws = np.random.default_rng(5).integers(0, sample.size, size=(statistics.BOOTSTRAP_RESAMPLES, sample.size))
    looped = [stats.trim_mean(sample[row], 0.25) for row in draws]
    expected = np.quantile(looped, 0.025), np.quantile(looped, 0.975)
    assert statistics.bootstrap_ci(sample, statistics.iqm, seed=5) == pytest.approx(expected, rel=1e-12)
    scores, baseline = sample, np.random.default_rng(3).normal(-1.0, 0.1, 40)
    looped = [np.mean(scores[row] > baseline[row]) for row in draws]  # continuous data: no ties
    expected = np.quantile(looped, 0.025), np.quantile(looped, 0.975)
    assert statistics.paired_bootstrap_ci(scores, baseline, seed=5) == pytest.approx(expected, rel=1e-12)


def test_intervals_stay_within_the_metrics_range():
    overshoot = [0.5, 10.1]  # two seeds: the t interval (t_0.975,1 = 12.7) reaches far below zero
    unclipped = statistics.summary(overshoot)
    assert unclipped["ci95"][0] < -50
    clipped = statistics.summary(overshoot, bounds=BOUNDS["overshoot"])
    assert clipped["ci95"] == [0.0, unclipped["ci95"][1]] and clipped["mean"] == unclipped["mean"]
    rewards = [-0.95, -0.01]  # every reward is at most 0
    assert statistics.summary(rewards, bounds=BOUNDS["total_reward"])["ci95"][1] == 0.0
    inside = [1.0, 1.1, 0.9, 1.05]  # an interval inside the range is the t interval itself
    assert statistics.summary(inside, bounds=(0.0, math.inf))["ci95"] == statistics.summary(inside)["ci95"]
