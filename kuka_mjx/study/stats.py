"""The statistics of the study report: intervals over seeds, comparisons, one run's success rate.

- `estimates`: each scenario's mean and interquartile mean (IQM) over its seeds, with percentile
  bootstrap intervals from rliable (its stratified bootstrap: each scenario's seeds resampled on
  their own). `curve_bands` does the same at every evaluation of a learning curve, and
  `profiles` gives rliable's performance profiles (fraction of runs above tau) with intervals.
- `compare`: the difference of two scenarios' means (or of two pools of scenarios, each
  scenario weighted equally) with a percentile bootstrap interval from scipy.stats.bootstrap,
  A's and B's seeds resampled independently, stratified by scenario.
- `wilson`: the Wilson interval of one run's success rate over its episodes (scipy), which,
  unlike p +- 1.96 sqrt(p (1 - p) / n), does not shrink to a point at p = 0 or 1.

Every bootstrap interval is *expanded* for small samples (Hesterberg 2015, "What teachers should
know about the bootstrap", sec. 5.2): it is read at the level 1 - 2 Phi(-sqrt(n / (n - 1))
t(1 - alpha / 2, n - 1)) of the bootstrap distribution instead of 1 - alpha (98.3 % at ten
seeds for a 95 % interval). The plain percentile interval is too narrow at ten seeds: on null
data shaped like final success rates, 8-11 % of two-scenario comparisons excluded 0 instead of
5 %; expanded, 3.5-6 % (tests/study/test_report_stats.py measures the rule the report uses). With
fewer than MIN_SEEDS seeds no interval decides anything: at three seeds a plain bootstrap
comparison false-alarms 10-27 % of the time, even pooled over 8 scenarios of 3 seeds each 8 %,
and an exact permutation test cannot reach 5 % (its smallest two-sided p-value with 3 + 3 seeds
is 0.1).

One method per kind of quantity, each named with its level wherever it is printed (`Method`):
- a mean (or IQM) over seeds: MEAN, rliable's stratified percentile bootstrap, expanded;
- a difference of two independent sets of seeds (or any weighted contrast of scenario means,
  e.g. a trend over robot counts): DIFF, scipy's percentile bootstrap, each scenario's seeds
  resampled apart, expanded; its p-value is the level at which that interval reaches the null
  (the counted tail; where no resample reaches the null, at most the bound 1/reps gives, the
  bootstrap's standard error's normal approximation);
- a seed-paired difference (seed k starts from the same networks in both arms): PAIRED, the same
  bootstrap of the per-seed differences, each pair of scenarios resampled apart;
- where a mean-over-seeds curve crosses a threshold (a dose-response's breaking magnitude): CROSSING,
  the crossing of each resample of the seeds (one resample for the whole curve), expanded;
- a success rate over episodes, or a fraction of seeds: RATE, the Wilson score interval (its
  p-value is the score test's, so "the interval excludes p0" and "p < 0.05" agree).
A table's family of tests is corrected by Benjamini-Hochberg (`bh`, scipy.stats.false_discovery_control:
false-discovery rate <= 5 %) and, the stricter reading, by Holm's step-down (`holm`: family-wise error
<= 5 %); the report shows both beside the uncorrected verdict.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Mapping, Sequence
from typing import TypeVar

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
MIN_SEEDS = 5  # fewer seeds in a scenario: its intervals are shown but decide nothing
REPS = 5000  # bootstrap resamples
TRIM = 0.25  # the IQM: the mean of the middle 50 % (rliable's aggregate_iqm is trim_mean(x, 0.25))

K = TypeVar("K", bound=Hashable)
ALPHA = 1 - CONFIDENCE


@dataclasses.dataclass(frozen=True)
class Method:
    """An interval method's name and nominal level, printed with every interval it makes."""

    name: str
    level: float = CONFIDENCE

    def caption(self) -> str:
        return f"{self.level:.0%} {self.name}"


_EXPANDED = "expanded for small samples (read at 1 - 2 Phi(-sqrt(n/(n-1)) t(0.975, n-1)): 98.3 % at 10 seeds)"
MEAN = Method(f"rliable stratified percentile bootstrap over seeds, {_EXPANDED}")
DIFF = Method(f"two-sample stratified percentile bootstrap (scipy.stats.bootstrap), {_EXPANDED}")
PAIRED = Method(f"seed-paired percentile bootstrap of the per-seed differences (scipy.stats.bootstrap), {_EXPANDED}")
RATE = Method("Wilson score interval (scipy.stats.binomtest)")
CROSSING = Method(
    "percentile bootstrap over seeds of where the mean curve crosses the threshold (the seeds resampled together "
    f"at every magnitude and for base; study/dose.py), {_EXPANDED}"
)


def expanded_level(n: int, confidence: float = CONFIDENCE) -> float:
    """The level at which to read a bootstrap distribution of n seeds for a `confidence` interval."""
    if n < 2:
        return confidence
    z = math.sqrt(n / (n - 1)) * stats.t.ppf(1 - (1 - confidence) / 2, n - 1)
    return min(float(1 - 2 * stats.norm.sf(z)), 1 - 1e-6)  # 1.0 in floats at n = 2: the bootstrap's range


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A point estimate over n seeds and its interval (nan when it has none)."""

    value: float
    low: float
    high: float
    n: int
    method: Method = MEAN

    @property
    def decides(self) -> bool:
        return self.n >= MIN_SEEDS and math.isfinite(self.low) and math.isfinite(self.high)

    def text(self, fmt: str = ".2f") -> str:
        if not math.isfinite(self.value):
            return "—"
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return f"{self.value:{fmt}}"
        return f"{self.value:{fmt}} [{self.low:{fmt}}, {self.high:{fmt}}]"


NAN = Estimate(math.nan, math.nan, math.nan, 0)


def _seeded(seed: int):
    """rliable draws its resamples from numpy's global generator: seed it, then put it back."""

    class _Ctx:
        def __enter__(self):
            self.state = np.random.get_state()
            np.random.seed(seed)

        def __exit__(self, *exc):
            np.random.set_state(self.state)

    return _Ctx()


def _column_estimates(matrix: np.ndarray, func, reps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """func's values on matrix (seeds x columns) and their intervals, columns resampled apart."""
    from rliable import library as rly

    n = matrix.shape[0]
    with _seeded(seed):
        point, interval = rly.get_interval_estimates(
            {"x": matrix}, func, reps=reps, confidence_interval_size=expanded_level(n)
        )
    return np.asarray(point["x"]), np.asarray(interval["x"])


def _by_length(samples: Mapping[K, np.ndarray]) -> dict[int, list[K]]:
    out: dict[int, list[K]] = {}
    for key, x in samples.items():
        out.setdefault(len(x), []).append(key)
    return out


def estimates(samples: Mapping[K, np.ndarray], reps: int = REPS, seed: int = 0) -> dict[K, dict[str, Estimate]]:
    """{key: {"mean": ..., "iqm": ...}} for each sample (one value per seed; nan values dropped).

    Samples of the same size are bootstrapped in one rliable call, one column each.
    """
    clean = {k: np.asarray(x, float)[np.isfinite(np.asarray(x, float))] for k, x in samples.items()}
    out: dict[K, dict[str, Estimate]] = {}
    for n, keys in _by_length(clean).items():
        if n == 0:
            out |= {k: {"mean": NAN, "iqm": NAN} for k in keys}
            continue
        m = np.stack([clean[k] for k in keys], axis=1)
        if n == 1:
            out |= {k: {s: Estimate(float(m[0, i]), math.nan, math.nan, 1) for s in ("mean", "iqm")}
                    for i, k in enumerate(keys)}  # fmt: skip
            continue
        cols = len(keys)

        def func(s: np.ndarray) -> np.ndarray:
            return np.concatenate([s.mean(0), stats.trim_mean(s, TRIM, axis=0)])

        point, interval = _column_estimates(m, func, reps, seed)
        for i, k in enumerate(keys):
            out[k] = {
                name: Estimate(float(point[j * cols + i]), *map(float, interval[:, j * cols + i]), n)
                for j, name in enumerate(("mean", "iqm"))
            }
    return out


def estimates_apart(samples: Mapping[K, np.ndarray], reps: int = REPS, seed: int = 0) -> dict[K, dict[str, Estimate]]:
    """`estimates` with each sample bootstrapped on its own (one rliable call per key, slower): a key's
    interval then depends on its own values only, not on which other keys a report estimates beside
    it (rliable draws a call's columns from one stream, so adding a column moves the others)."""
    return {k: estimates({k: x}, reps, seed)[k] for k, x in samples.items()}


def curve_bands(
    curves: Mapping[K, np.ndarray], reps: int = REPS, seed: int = 0
) -> dict[K, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """{key: (mean, low, high)} at each evaluation of curves[key] (seeds x evaluations).

    Curves with the same number of seeds are bootstrapped in one rliable call (every
    evaluation a column, resampled on its own); a curve with a nan, or of one seed, gets no band.
    """
    out: dict[K, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    arrays = {k: np.asarray(v, float) for k, v in curves.items()}
    by_seeds: dict[int, list[K]] = {}
    for key, ys in arrays.items():
        if ys.ndim != 2 or len(ys) < 2 or not np.isfinite(ys).all():
            mean = ys.mean(0) if ys.ndim == 2 and len(ys) else np.array([])
            out[key] = (mean, mean, mean)
        else:
            by_seeds.setdefault(len(ys), []).append(key)
    for keys in by_seeds.values():
        m = np.concatenate([arrays[k] for k in keys], axis=1)
        point, interval = _column_estimates(m, lambda s: s.mean(0), reps, seed)
        i = 0
        for k in keys:
            j = i + arrays[k].shape[1]
            out[k] = (point[i:j], interval[0, i:j], interval[1, i:j])
            i = j
    return out


def profiles(
    samples: Mapping[K, np.ndarray], taus: np.ndarray, reps: int = REPS, seed: int = 0
) -> dict[K, tuple[np.ndarray, np.ndarray]]:
    """rliable's performance profile of each sample: (fraction of seeds > tau, its interval (2, taus))."""
    clean = {k: np.asarray(x, float)[np.isfinite(np.asarray(x, float))] for k, x in samples.items()}
    out = {}
    for n, keys in _by_length(clean).items():
        if n == 0:
            continue
        m = np.stack([clean[k] for k in keys], axis=1)

        def func(s: np.ndarray) -> np.ndarray:
            return (s[:, :, None] > taus).mean(0).ravel()

        if n == 1:
            point, interval = func(m), np.stack([func(m)] * 2)
        else:
            point, interval = _column_estimates(m, func, reps, seed)
        t = len(taus)
        for i, k in enumerate(keys):
            out[k] = (point[i * t : (i + 1) * t], interval[:, i * t : (i + 1) * t])
    return out


@dataclasses.dataclass(frozen=True)
class Difference:
    """mean(A) - mean(B) with its interval; `n` is the fewest seeds of any scenario it read."""

    value: float
    low: float
    high: float
    n: int
    method: Method = DIFF
    p: float = math.nan  # two-sided p-value of the null `null` (nan without an interval)
    null: float = 0.0

    @property
    def decides(self) -> bool:
        return self.n >= MIN_SEEDS and math.isfinite(self.low)

    @property
    def sign(self) -> int:
        """+1: A > B, -1: A < B (the interval excludes 0 and there are enough seeds), 0: neither."""
        if not self.decides:
            return 0
        return 1 if self.low > 0 else -1 if self.high < 0 else 0

    def text(self, fmt: str = "+.3f") -> str:
        if not math.isfinite(self.low):
            return f"{self.value:{fmt}}"
        return f"{self.value:{fmt}} [{self.low:{fmt}}, {self.high:{fmt}}]"


def _expanded_p(q: float, n: int) -> float:
    """The nominal alpha whose expanded interval has two-sided tail mass q: inverts
    1 - level(alpha) = 2 Phi(-sqrt(n / (n - 1)) t(1 - alpha / 2, n - 1))."""
    if n < 2 or q >= 1:
        return min(q, 1.0)
    t = -stats.norm.ppf(q / 2) / math.sqrt(n / (n - 1))
    return float(min(1.0, 2 * stats.t.sf(t, n - 1)))


def _bootstrap_p(boot: np.ndarray, value: float, null: float, n: int) -> float:
    """The p-value that goes with the expanded percentile interval: the nominal alpha at which the
    interval's end reaches `null`, so p < 0.05 exactly when the 95 % interval excludes it.

    The tail beyond `null` is counted. Where no resample reaches `null` the count only bounds p
    (at ~1/reps, which no correction for many tests could use): there p is the smaller of that bound
    and the normal approximation from the bootstrap's standard error (both far below 0.05: the
    decision is the same)."""
    boot = np.asarray(boot, float)
    beyond = int(min(np.sum(boot <= null), np.sum(boot >= null)))
    counted = _expanded_p(min(1.0, 2 * (beyond + 1) / (len(boot) + 1)), n)
    if beyond > 0:
        return counted
    se = float(np.std(boot))
    normal = _expanded_p(float(2 * stats.norm.sf(abs(value - null) / se)), n) if se > 0 else 0.0
    return min(counted, normal)


def contrast(
    samples: Sequence[np.ndarray], weights: Sequence[float], reps: int = REPS, seed: int = 0,
    null: float = 0.0, paired: bool = False, n_level: int | None = None,
) -> Difference:  # fmt: skip
    """sum_j weights[j] * mean(samples[j]) with its interval (DIFF; PAIRED when `paired`, the
    samples then being per-seed differences) and the p-value of `null`.

    Every sample's seeds are resampled on their own (stratified); the level is the expanded one
    of `n_level` seeds (default: the fewest of any sample). nan values are dropped.
    """
    xs = [np.asarray(x, float)[np.isfinite(np.asarray(x, float))] for x in samples]
    method = PAIRED if paired else DIFF
    if not xs or min(len(x) for x in xs) == 0:
        return Difference(math.nan, math.nan, math.nan, 0, method, null=null)
    w = np.asarray(weights, float)
    value = float(sum(wj * x.mean() for wj, x in zip(w, xs)))
    fewest = min(len(x) for x in xs)
    if fewest < 2:
        return Difference(value, math.nan, math.nan, fewest, method, null=null)

    def stat(*ys: np.ndarray, axis: int = -1) -> np.ndarray:
        return sum(wj * y.mean(axis) for wj, y in zip(w, ys))

    n = n_level or fewest
    res = stats.bootstrap(
        tuple(xs), stat, n_resamples=reps, vectorized=True, method="percentile",
        confidence_level=expanded_level(n), random_state=np.random.default_rng(seed),
    )  # fmt: skip
    low, high = res.confidence_interval
    p = _bootstrap_p(res.bootstrap_distribution, value, null, n)
    return Difference(value, float(low), float(high), fewest, method, p, null)


def compare(
    a: Sequence[np.ndarray], b: Sequence[np.ndarray], reps: int = REPS, seed: int = 0, null: float = 0.0
) -> Difference:
    """Pooled mean of A's scenarios minus B's (each scenario's mean weighted equally), DIFF.

    `a` and `b` hold one array of per-seed values per scenario (nan values dropped). The
    interval resamples every scenario's seeds independently (a stratified two-sample bootstrap)
    and is read at the expanded level of the smaller pool's seed count.
    """
    a = [np.asarray(x, float)[np.isfinite(np.asarray(x, float))] for x in a]
    b = [np.asarray(x, float)[np.isfinite(np.asarray(x, float))] for x in b]
    if not a or not b or min(len(x) for x in (*a, *b)) == 0:
        return Difference(math.nan, math.nan, math.nan, 0, null=null)
    weights = [1 / len(a)] * len(a) + [-1 / len(b)] * len(b)
    n = min(sum(len(x) for x in a), sum(len(x) for x in b))
    return contrast([*a, *b], weights, reps, seed, null, n_level=n)


def compare_paired(
    a: Sequence[np.ndarray], b: Sequence[np.ndarray], reps: int = REPS, seed: int = 0, null: float = 0.0
) -> Difference:
    """Like `compare`, but a[j][k] and b[j][k] are the same seed k (same initial networks): the
    per-seed differences a[j] - b[j] are bootstrapped, each pair j resampled on its own (PAIRED).
    A seed with nan in either arm is dropped from its pair."""
    if len(a) != len(b) or any(len(x) != len(y) for x, y in zip(a, b)):
        raise ValueError("paired samples must have the same seeds in both arms")
    d = [np.asarray(x, float) - np.asarray(y, float) for x, y in zip(a, b)]
    d = [x[np.isfinite(x)] for x in d]
    n = sum(len(x) for x in d)
    return contrast(d, [1 / len(d)] * len(d), reps, seed, null, paired=True, n_level=n or None)


def rate_p(k: int, n: int, p0: float) -> float:
    """Score-test p-value of k successes in n against p0: < 0.05 exactly when Wilson's 95 % interval
    excludes p0."""
    if n == 0:
        return math.nan
    z = (k / n - p0) / math.sqrt(p0 * (1 - p0) / n)
    return float(2 * stats.norm.sf(abs(z)))


# Below this a p-value is printed as a bound: a normal tail far out underflows to 0.0, and
# "p 0" (or a Holm p of 0, m times it) would claim certainty no test gives.
P_FLOOR = 1e-12


def p_text(p: float) -> str:
    """A p-value as the reports print it: two digits, a bound below P_FLOOR, — when there is none."""
    if not math.isfinite(p):
        return "—"
    return f"< {P_FLOOR:g}" if p < P_FLOOR else f"{p:.2g}"


def holm(p: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (nan entries stay nan and do not count in the family)."""
    p = np.asarray(p, float)
    out = np.full(p.shape, math.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = len(ok)
    if not m:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out[order] = np.minimum(adj, 1.0)
    return out


def bh(p: Sequence[float]) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (scipy), nan entries left out of the family."""
    p = np.asarray(p, float)
    out = np.full(p.shape, math.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = stats.false_discovery_control(p[ok], method="bh")
    return out


def wilson(success: float, episodes: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson interval of a success rate measured on `episodes` episodes (nan without episodes)."""
    if not episodes or not math.isfinite(success):
        return math.nan, math.nan
    k = min(episodes, max(0, round(success * episodes)))
    ci = stats.binomtest(k, episodes).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)
