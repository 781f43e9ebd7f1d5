"""A dose-response's breaking magnitude: where a group's mean success over seeds, interpolated in log
magnitude between grid points, first falls BREAK_DROP below base's, seed-paired with base; its
interval (stats.CROSSING) resamples the seeds, the same resample for every magnitude and for base,
and reads the crossing again. A curve need not stay down: where the mean comes back within
BREAK_DROP of base's at a larger grid magnitude, the breaking magnitude says so (`back`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from kuka_mjx.study import stats
from kuka_mjx.study.dose_grid import Cell

BREAK_DROP = 0.05  # a group is broken where its success falls this far below base's


@dataclasses.dataclass(frozen=True)
class Breaking:
    """Where a group's success first falls BREAK_DROP below base's, and its interval (stats.CROSSING).

    -inf: already at the grid's first magnitude; +inf: nowhere on the grid (a bound may be either)."""

    value: float
    low: float
    high: float
    n: int  # seeds
    grid: tuple[float, float]  # the grid's first and last magnitudes
    # the first grid magnitude past the break where the mean is within BREAK_DROP of base's again (a
    # point of the mean curve, no interval: the cells' own intervals show how sure it is); nan: none
    back: float = math.nan

    def text(self, unit: str = "") -> str:
        def f(x: float) -> str:
            if math.isnan(x):
                return "—"
            if x == -math.inf:
                return f"<= {self.grid[0]:.3g}"
            if x == math.inf:
                return f"> {self.grid[1]:.3g}"
            return f"{x:.3g}"

        unit = f" {unit}" if unit else ""
        if math.isnan(self.value):
            return "—"
        back = "" if math.isnan(self.back) else f"; mean back above at {self.back:.3g}{unit}"
        return f"{f(self.value)}{unit} [{f(self.low)}, {f(self.high)}]{back}"


def crossing(magnitudes: np.ndarray, drop: np.ndarray) -> float:
    """The first magnitude where `drop` (success minus base's, by magnitude) falls below -BREAK_DROP,
    interpolated in log magnitude; -inf where the first already does, +inf where none does."""
    below = np.nonzero(drop < -BREAK_DROP)[0]
    if len(below) == 0:
        return math.inf
    i = int(below[0])
    if i == 0:
        return -math.inf
    x0, x1 = math.log(magnitudes[i - 1]), math.log(magnitudes[i])
    t = (drop[i - 1] + BREAK_DROP) / (drop[i - 1] - drop[i])
    return float(math.exp(x0 + t * (x1 - x0)))


def back_above(magnitudes: np.ndarray, drop: np.ndarray) -> float:
    """The first grid magnitude after the first crossing (`crossing`) where `drop` is back at or above
    -BREAK_DROP; nan where the curve never breaks or stays broken."""
    below = np.nonzero(drop < -BREAK_DROP)[0]
    if len(below) == 0:
        return math.nan
    above = np.nonzero(drop[below[0] :] >= -BREAK_DROP)[0]
    return float(magnitudes[below[0] + above[0]]) if len(above) else math.nan


def breaking(row: Sequence[Cell], group: str, base: dict[int, float], reps: int = stats.REPS) -> Breaking:
    """The breaking magnitude of `group` over one (kind, count)'s cells, seed-paired with base."""
    mags = np.array([c.magnitude for c in row])
    grid = (float(mags[0]), float(mags[-1]))
    seeds = sorted(set(base).intersection(*(set(c.seeds) for c in row)))
    if len(seeds) < 2:  # too few seeds shared with base (or no base run at all)
        return Breaking(math.nan, math.nan, math.nan, len(seeds), grid)
    d = np.array([[c.success[group][c.seeds.index(k)] - base[k] for c in row] for k in seeds])
    if not np.isfinite(d).all():  # a group without robots
        return Breaking(math.nan, math.nan, math.nan, len(seeds), grid)
    curve = d.mean(0)  # the mean drop from base, by magnitude
    value = crossing(mags, curve)
    rng = np.random.default_rng(0)
    boot = np.array([crossing(mags, d[rng.integers(0, len(seeds), len(seeds))].mean(0)) for _ in range(reps)])
    level = stats.expanded_level(len(seeds))
    # inverted_cdf: a resample's crossing, never an interpolation between two (which +-inf would make nan)
    low, high = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return Breaking(value, float(low), float(high), len(seeds), grid, back_above(mags, curve))
