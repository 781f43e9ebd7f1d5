"""The claims' measurements, one value per seed: whether a seed's curve has plateaued and it has
converged, its instability above the binomial noise floor, and its initial and first evaluations.

The windows and thresholds are claims_terms'; the rules (claims_rules) decide parts from these.
"""

from __future__ import annotations

import math

import numpy as np

from kuka_mjx import runs as run_io
from kuka_mjx.study.claims_terms import BOTH, LAST_FRACTION, PLATEAU_RISE
from kuka_mjx.study.results import Summary


def window(n: int) -> int:
    return min(n, max(2, math.ceil(LAST_FRACTION * n)))


def plateaued(s: Summary) -> np.ndarray | None:
    """Per seed: the last window's mean training success (all robots: a group's few episodes per
    evaluation are too noisy to date a plateau) exceeds the window before by < PLATEAU_RISE
    (None without curves: the level alone decides)."""
    if not s.has_curves:
        return None
    out = []
    for r in s.runs:
        x = r.metrics["all_success"]
        k = window(len(x))
        before = x[-2 * k : -k] if len(x) >= 2 * k else x[:-k]
        out.append(len(before) == 0 or float(np.mean(x[-k:]) - np.mean(before)) < PLATEAU_RISE)
    return np.array(out, bool)


def converged(s: Summary, level: float, group: str = "all") -> np.ndarray:
    """Per seed: final success in `group` >= level (BOTH: in the clean and in the perturbed group; base
    has only clean robots) and a plateau."""
    if group == BOTH:
        pert = s.success("perturbed")
        ok = (s.success("clean") >= level) & (~np.isfinite(pert) | (pert >= level))
    else:
        ok = s.success(group) >= level
    flat = plateaued(s)
    return ok if flat is None else ok & flat


def instability(s: Summary, group: str = "all") -> dict[str, np.ndarray]:
    """Per seed, over the last window of training evaluations: `raw` the std of success, `floor`
    the std that binomial noise of the evaluation's episodes alone gives, `excess` the signed root of
    the unbiased excess variance var(x) - mean(x (1 - x) / (m - 1)) (m episodes per evaluation)."""
    raw, floor, excess = [], [], []
    for r in s.runs:
        x = r.metrics[f"{group}_success"]
        x = x[-window(len(x)) :]
        m = run_io.group_sizes(r.config)[group] * r.config.eval_episodes
        noise, v = excess_variance(x, m)
        raw.append(float(np.std(x)))
        floor.append(math.sqrt(noise))
        excess.append(math.copysign(math.sqrt(abs(v)), v))
    return {k: np.array(v) for k, v in (("raw", raw), ("floor", floor), ("excess", excess))}


def excess_variance(x: np.ndarray, m: int, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """(binomial noise variance, sample variance less it) of success rates x, each measured on m
    episodes: x (1 - x) / (m - 1) is unbiased for p (1 - p) / m, so the excess is unbiased for the
    variance of the true success rate over the window (0 when only the episodes vary)."""
    x = np.asarray(x, float)
    noise = np.mean(x * (1 - x), axis=axis) / max(m - 1, 1)
    return noise, np.var(x, ddof=1, axis=axis) - noise


def episodes_per_eval(s: Summary, group: str = "all") -> int:
    return int(run_io.group_sizes(s.runs[0].config)[group] * s.runs[0].config.eval_episodes)


def initial_eval(s: Summary, group: str = "all", metric: str = "score") -> np.ndarray | None:
    """Each seed's initial (step-0) policy's `metric` from initial.json; None unless every seed has one."""
    if any(r.initial is None for r in s.runs):
        return None
    return np.array([float(r.initial[group][metric]) for r in s.runs])


def first_eval(s: Summary, group: str = "all") -> np.ndarray:
    """Each seed's first training evaluation's success: the nearest the runs record to the initial policy."""
    return np.array([float(r.metrics[f"{group}_success"][0]) for r in s.runs])
