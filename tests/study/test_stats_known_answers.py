"""Known-answer tests of the study's one statistics layer (study/stats.py): synthetic data with a
known truth, many draws, fixed seeds.

Tolerances come from the draw counts: a rate measured on N independent draws has binomial
standard error sqrt(r (1 - r) / N), and each band below is about three of them wide on each side
of the nominal rate (N = 300: 95 % +- 3.8 points), so a correct method fails it with probability
well under 1 % while a method off by the amounts seen in practice (the plain percentile
bootstrap's 8-11 % false alarms at 10 seeds) falls outside it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from kuka_mjx.study import claims, stats

DRAWS = 300
REPS = 1000  # bootstrap resamples per interval here (the report's default is stats.REPS)


def band(rate: float, n: int = DRAWS) -> tuple[float, float]:
    """rate +- 3 binomial standard errors over n draws."""
    se = (rate * (1 - rate) / n) ** 0.5
    return rate - 3 * se, rate + 3 * se


def finals(rng: np.random.Generator, n: int, size: int = 1) -> np.ndarray:
    """Final success rates of n seeds shaped like the study's good scenarios: Beta(16, 4), mean 0.8."""
    return rng.beta(16, 4, (size, n)).squeeze(0) if size == 1 else rng.beta(16, 4, (size, n))


def test_mean_interval_covers_the_true_mean_95_percent():
    """MEAN (rliable, expanded) over 10 seeds: 300 sets in one rliable call, one column each."""
    rng = np.random.default_rng(1)
    sets = finals(rng, 10, DRAWS)
    est = stats.estimates({i: sets[i] for i in range(DRAWS)}, reps=REPS)
    covered = np.mean([e["mean"].low <= 0.8 <= e["mean"].high for e in est.values()])
    lo, hi = band(0.95)
    assert lo <= covered <= hi, covered
    assert all(e["mean"].method is stats.MEAN for e in est.values())


def test_two_sample_difference_covers_the_true_difference_95_percent():
    rng = np.random.default_rng(2)
    a, b = finals(rng, 10, DRAWS), finals(rng, 10, DRAWS) - 0.05  # true difference +0.05
    ds = [stats.compare([a[i]], [b[i]], reps=REPS, seed=i) for i in range(DRAWS)]
    covered = np.mean([d.low <= 0.05 <= d.high for d in ds])
    lo, hi = band(0.95)
    assert lo <= covered <= hi, covered
    assert all(d.method is stats.DIFF for d in ds)


def test_paired_difference_covers_the_true_difference_95_percent():
    """Seed k shares its initial networks in both arms: a common per-seed term, which pairing removes."""
    rng = np.random.default_rng(3)
    common = rng.normal(0.0, 0.1, (DRAWS, 10))
    a = 0.8 + common + rng.normal(0.0, 0.03, (DRAWS, 10))
    b = 0.75 + common + rng.normal(0.0, 0.03, (DRAWS, 10))
    ds = [stats.compare_paired([a[i]], [b[i]], reps=REPS, seed=i) for i in range(DRAWS)]
    covered = np.mean([d.low <= 0.05 <= d.high for d in ds])
    lo, hi = band(0.95)
    assert lo <= covered <= hi, covered
    # the pairing pays: the two-sample interval of the same data is wider on every draw checked
    wide = [stats.compare([a[i]], [b[i]], reps=REPS, seed=i) for i in range(20)]
    assert all(w.high - w.low > d.high - d.low for w, d in zip(wide, ds[:20]))
    with pytest.raises(ValueError):
        stats.compare_paired([a[0]], [b[0][:9]])


def test_wilson_interval_covers_95_percent_exactly_computed():
    """RATE: the exact coverage over the binomial distribution (no draws) at 60 episodes, for success
    rates across 0.05-0.95: on average 95 % (within a point), never below 92 %."""
    n = 60
    ks = np.arange(n + 1)
    intervals = np.array([stats.wilson(k / n, n) for k in ks])
    coverage = []
    for p in np.linspace(0.05, 0.95, 91):
        inside = (intervals[:, 0] <= p) & (p <= intervals[:, 1])
        coverage.append(float(sps.binom.pmf(ks, n, p)[inside].sum()))
    assert abs(np.mean(coverage) - 0.95) < 0.01 and min(coverage) > 0.92, (np.mean(coverage), min(coverage))
    # its p-value is the score test's: p < 0.05 exactly where the interval excludes 0.5
    for k in range(11):
        low, high = stats.wilson(k / 10, 10)
        assert (stats.rate_p(k, 10, 0.5) < 0.05) == (not low <= 0.5 <= high), k


def test_bootstrap_p_value_is_calibrated_under_the_null_and_agrees_with_the_interval():
    rng = np.random.default_rng(4)
    a, b = finals(rng, 10, DRAWS), finals(rng, 10, DRAWS)
    ds = [stats.compare([a[i]], [b[i]], reps=REPS, seed=i) for i in range(DRAWS)]
    p = np.array([d.p for d in ds])
    lo, hi = band(0.05)
    assert lo <= np.mean(p < 0.05) <= hi, np.mean(p < 0.05)
    assert np.mean((p < 0.05) == np.array([d.sign != 0 for d in ds])) >= 0.97  # skew aside, one decision


def test_corrections_hold_the_family_wise_and_false_discovery_rates():
    """Families of 20 tests with exact uniform null p-values (2000 families): Holm and BH each make a
    false discovery in at most 5 % of families (+ 3 standard errors); with 5 planted effects
    (p ~ 1e-4), both find them and BH's false discoveries stay <= 5 % of its discoveries."""
    rng = np.random.default_rng(5)
    null = rng.random((2000, 20))
    holm_any = np.mean([np.any(stats.holm(f) < 0.05) for f in null])
    bh_any = np.mean([np.any(stats.bh(f) < 0.05) for f in null])
    assert holm_any <= band(0.05, 2000)[1] and bh_any <= band(0.05, 2000)[1], (holm_any, bh_any)
    assert np.mean([np.any(f < 0.05) for f in null]) > 0.6  # uncorrected: 1 - 0.95^20 = 64 %
    planted = null.copy()
    planted[:, :5] = rng.uniform(0, 2e-4, (2000, 5))
    found_holm = np.mean([np.all(stats.holm(f)[:5] < 0.05) for f in planted])
    found_bh = [stats.bh(f) < 0.05 for f in planted]
    assert found_holm > 0.99 and np.mean([f[:5].all() for f in found_bh]) > 0.99
    fdp = np.mean([f[5:].sum() / max(f.sum(), 1) for f in found_bh])
    assert fdp <= 0.05, fdp
    assert np.isnan(stats.holm([0.01, np.nan])[1]) and stats.holm([0.01, np.nan])[0] == pytest.approx(0.01)


def test_paired_null_families_false_alarm_at_most_5_percent_after_correction_and_a_planted_effect_is_found():
    """End to end: 40 families of 10 seed-paired null comparisons of 10 seeds (the study's shape):
    families with any Holm or BH discovery are at most 4 of 40 (the 95 % quantile of Binomial(40,
    0.05)); uncorrected, most families have one. One planted effect of 2 seed std per family is found
    after correction in most families."""
    rng = np.random.default_rng(6)
    any_holm = any_bh = any_raw = found = 0
    for _ in range(40):
        common = rng.normal(0.0, 0.1, (10, 10))
        a = 0.8 + common + rng.normal(0.0, 0.05, (10, 10))
        b = 0.8 + common + rng.normal(0.0, 0.05, (10, 10))
        b[0] -= 0.1  # planted: arm b of test 0 lower by 2 std of the paired difference (0.05 * sqrt 2 ~ 0.07)
        p = np.array([stats.compare_paired([a[t]], [b[t]], reps=500, seed=t).p for t in range(10)])
        any_holm += bool(np.any(stats.holm(p)[1:] < 0.05))
        any_bh += bool(np.any(stats.bh(p)[1:] < 0.05))
        any_raw += bool(np.any(p[1:] < 0.05))
        found += bool(stats.holm(p)[0] < 0.05)
    assert any_holm <= 4 and any_bh <= 4, (any_holm, any_bh)
    assert any_raw > any_holm
    assert found >= 30, found


def test_noise_floor_removes_binomial_noise_of_the_evaluations():
    """A policy of constant true success 0.8 evaluated on 60 episodes, 3 evaluations per window, 20,000
    windows: the raw std is ~0.05 of pure noise; the excess variance averages 0 (within 3 standard
    errors), and a planted true wobble of std 0.05 is recovered as excess variance 0.0025."""
    rng = np.random.default_rng(7)
    x = rng.binomial(60, 0.8, (20000, 3)) / 60
    noise, excess = claims.excess_variance(x, 60)
    assert np.sqrt(np.mean(np.var(x, ddof=1, axis=1))) == pytest.approx(np.sqrt(0.8 * 0.2 / 60), rel=0.05)
    assert abs(excess.mean()) < 3 * excess.std() / np.sqrt(len(excess))
    wobble = np.clip(0.8 + rng.normal(0.0, 0.05, (20000, 3)), 0, 1)
    _, planted = claims.excess_variance(rng.binomial(60, wobble) / 60, 60)
    assert planted.mean() == pytest.approx(0.0025, abs=3 * planted.std() / np.sqrt(len(planted)) + 1e-4)
