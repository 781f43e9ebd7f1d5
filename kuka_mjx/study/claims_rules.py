"""The rules that decide a claim's parts: `RULES` maps a rule's name to its words for the verdict
rule, how a part is named, and the function that decides it on a study.

A `PartSpec` names one rule and the scenarios it reads (checked against `RULES` when made); a
rule's function gives the part's `Part`: its outcome, its evidence and the p-value of its decision.
The claims that use them, and the correction over the claims table, are kuka_mjx.study.claims.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from kuka_mjx.study import stats
from kuka_mjx.study.claims_measures import converged, initial_eval, instability
from kuka_mjx.study.claims_terms import (
    BOTH,
    CONTRADICTED,
    CONVERGE_FRACTION,
    GROUPS,
    HOLDS,
    NO_DIFFERENCE,
    NOT_TESTED,
    PLATEAU_RISE,
    STABILITY_MARGIN,
    UNDECIDED,
)
from kuka_mjx.study.results import INITIAL as INITIAL_FILE
from kuka_mjx.study.results import Study, Summary

_TWO_SIDED = ("hurts_more", "less_stable", "not_less_stable", "converges_less_often")  # rules that need b


# -- a part: what it asks, and what it came to -----------------------------------------------


@dataclasses.dataclass(frozen=True)
class PartSpec:
    """One part: `rule` (a key of RULES) applied to scenarios `a` (and `b`), in robot group `group`."""

    rule: str
    a: tuple[str, ...]
    b: tuple[str, ...] = ()
    group: str = "all"

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ValueError(f"unknown rule {self.rule!r} (one of {', '.join(RULES)})")
        if self.group not in GROUPS + (BOTH,) or (self.group == BOTH and "converge" not in self.rule):
            raise ValueError(f"unknown group {self.group!r} (one of {', '.join(GROUPS)}; {BOTH!r} for converges rules)")
        if not self.a:
            raise ValueError(f"rule {self.rule!r} needs scenarios a")
        if self.rule in _TWO_SIDED and not self.b:
            raise ValueError(f"rule {self.rule!r} compares scenarios a with scenarios b: b is missing")

    def describe(self) -> str:
        return RULES[self.rule].describe(self)


@dataclasses.dataclass
class Part:
    """A part's outcome before correction, its evidence, and the p-value of its decision."""

    outcome: str  # HOLDS, CONTRADICTED, UNDECIDED or NOT_TESTED
    evidence: str
    p: float = math.nan  # nan: not decided by a test (not tested, too few seeds, or a rule's precondition)
    corrected: str = ""  # the outcome after Benjamini-Hochberg over the table's family (set by `evaluate`)
    p_bh: float = math.nan
    holm: str = ""  # the outcome after Holm over the same family
    p_holm: float = math.nan

    @property
    def tested(self) -> bool:
        return math.isfinite(self.p)


# -- rules -------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Rule:
    """A rule: the words for the verdict rule, how a part is named, and how it is decided."""

    text: str
    describe: Callable[[PartSpec], str]
    decide: Callable[[Study, PartSpec, float], Part]
    curves: bool = False


def _g(spec: PartSpec) -> str:
    if spec.group == BOTH:
        return " (both groups)"
    return "" if spec.group == "all" else f" ({spec.group})"


def _missing(study: Study, names: Iterable[str], curves: bool = False) -> Part | None:
    names = list(dict.fromkeys(names))
    gone = [x for x in names if x not in study.sums]
    if gone:
        return Part(NOT_TESTED, f"{', '.join(names)}: {', '.join(gone)} not run")
    if curves:
        flat = [x for x in names if not study.sums[x].has_curves]
        if flat:
            return Part(NOT_TESTED, f"{', '.join(names)}: no learning curves for {', '.join(flat)}")
    return None


def _diff(study: Study, a: Sequence[str], b: Sequence[str], values: Callable[[Summary], np.ndarray],
          null: float = 0.0) -> stats.Difference:  # fmt: skip
    """Pooled A - B: seed-paired when every pair has the same seeds (same initial networks), else two-sample."""
    xa, xb = [study.sums[x] for x in a], [study.sums[y] for y in b]
    if len(xa) == len(xb) and all(sa.seeds == sb.seeds for sa, sb in zip(xa, xb)):
        return stats.compare_paired([values(s) for s in xa], [values(s) for s in xb], study.reps, null=null)
    return stats.compare([values(s) for s in xa], [values(s) for s in xb], study.reps, null=null)


def _short(d: stats.Difference) -> str:
    return "paired" if d.method is stats.PAIRED else "two-sample"


def _dtext(d: stats.Difference) -> str:
    return f"{d.text()} ({_short(d)})"


def _direction(d: stats.Difference, expect: int, more: str, less: str, na: int, nb: int) -> Part:
    """A part that expects the sign `expect` of d: holds when d's interval excludes 0 on that side."""
    if not d.decides:
        return Part(UNDECIDED, f"undecided: {d.n} seeds < {stats.MIN_SEEDS}")
    if d.sign == 0:
        return Part(UNDECIDED, f"{NO_DIFFERENCE} ({na} vs {nb} seeds)", d.p)
    return Part(HOLDS if d.sign == expect else CONTRADICTED, less if d.sign < 0 else more, d.p)


def _base_converges(study: Study, level: float, group: str) -> str | None:
    if "base" not in study.sums:
        return None
    return _converges(study, PartSpec("converges", ("base",)), level).outcome  # base's robots are all clean


def _count_part(study: Study, name: str, conv: np.ndarray, label: str, negate: bool, level: float,
                group: str) -> Part:  # fmt: skip
    k, n = int(conv.sum()), len(conv)
    lo, hi = stats.wilson(k / n, n) if n else (math.nan, math.nan)
    text = f"{label}: {k}/{n} seeds converge (Wilson [{lo:.2f}, {hi:.2f}])"
    if n < stats.MIN_SEEDS:
        return Part(UNDECIDED, f"{text} -> undecided: {n} seeds < {stats.MIN_SEEDS}")
    p = stats.rate_p(k, n, CONVERGE_FRACTION)
    base = None if name == "base" else _base_converges(study, level, group)
    if lo > CONVERGE_FRACTION:
        return Part(CONTRADICTED if negate else HOLDS, f"{text} -> converges", p)
    if hi < CONVERGE_FRACTION and (base is None or base == HOLDS):
        return Part(HOLDS if negate else CONTRADICTED, f"{text} -> does not converge", p)
    if hi < CONVERGE_FRACTION:
        return Part(UNDECIDED, f"{text} -> does not converge, but neither does base (base: {base})")
    return Part(UNDECIDED, f"{text} -> undecided: the interval contains {CONVERGE_FRACTION}", p)


def _converges(study: Study, spec: PartSpec, level: float, negate: bool = False) -> Part:
    name = spec.a[0]
    if (miss := _missing(study, [name])) is not None:
        return miss
    s = study.sums[name]
    group = "clean" if name == "base" and spec.group in ("perturbed", BOTH) else spec.group
    conv = converged(s, level, group)
    flat = "" if s.has_curves else ", level only: no curves"
    part = _count_part(study, name, conv, f"{name}{_g(spec)}", negate, level, group)
    if group == BOTH:
        each = "; ".join(
            f"{g} {int(converged(s, level, g).sum())}/{s.n}, mean {study.final(name, g).text()}"
            for g in ("clean", "perturbed")
        )
        part.evidence += f"; per group: {each}{flat}"
    else:
        part.evidence += f"; mean final success {study.final(name, group).text()}{flat}"
    return part


def _not_converges(study: Study, spec: PartSpec, level: float) -> Part:
    return _converges(study, spec, level, negate=True)


def _bad_start(study: Study, spec: PartSpec, level: float) -> Part:
    name = spec.a[0]
    if (miss := _missing(study, [name], curves=True)) is not None:
        return miss
    s = study.sums[name]
    group = "all" if spec.group == BOTH else spec.group
    start = initial_eval(s, group)
    if start is None:
        how = f"python -m kuka_mjx.evaluate RESULTS/{name}-s*/ --initial --json RESULTS/{INITIAL_FILE}"
        return Part(NOT_TESTED, f"{name}: no {INITIAL_FILE} with every seed's initial policy ({how})")
    success = initial_eval(s, group, "success")
    order = sorted(range(s.n), key=lambda i: (start[i], s.seeds[i]))
    worst = np.array(sorted(order[: s.n // 2]), int)
    starts = ", ".join(f"s{s.seeds[i]} {start[i]:.0f}" for i in worst)
    conv = converged(s, level, spec.group)[worst]
    label = (
        f"{name}{_g(spec)}'s {len(worst)} seeds whose initial policy scores least (score at step 0: {starts}; "
        f"all {s.n} seeds' initial scores {np.min(start):.0f} to {np.max(start):.0f}, initial success "
        f"{np.min(success):.2f} to {np.max(success):.2f})"
    )
    return _count_part(study, name, conv, label, False, level, spec.group)


def _hurts_more(study: Study, spec: PartSpec, level: float) -> Part:
    names = [*spec.a, *spec.b]
    if (miss := _missing(study, names)) is not None:
        return miss
    d = _diff(study, spec.a, spec.b, lambda s: s.success(spec.group))
    na, nb = (sum(study.sums[x].n for x in xs) for xs in (spec.a, spec.b))
    la, lb = "+".join(spec.a), "+".join(spec.b)
    part = _direction(d, -1, f"{lb} hurts more", f"{la} hurts more", na, nb)
    part.evidence = f"{la} - {lb}{_g(spec)}: final success {_dtext(d)} -> {part.evidence}"
    return part


def _stability_values(group: str) -> Callable[[Summary], np.ndarray]:
    return lambda s: instability(s, group)["excess"]


def _less_stable(study: Study, spec: PartSpec, level: float) -> Part:
    if (miss := _missing(study, [*spec.a, *spec.b], curves=True)) is not None:
        return miss
    d = _diff(study, spec.a, spec.b, _stability_values(spec.group))
    na, nb = (sum(study.sums[x].n for x in xs) for xs in (spec.a, spec.b))
    la, lb = "+".join(spec.a), "+".join(spec.b)
    part = _direction(d, +1, f"{la} less stable", f"{la} more stable", na, nb)
    part.evidence = f"{la} - {lb}{_g(spec)}: instability above the noise floor {_dtext(d)} -> {part.evidence}"
    return part


def _not_less_stable(study: Study, spec: PartSpec, level: float) -> Part:
    if (miss := _missing(study, [*spec.a, *spec.b], curves=True)) is not None:
        return miss
    d = _diff(study, spec.a, spec.b, _stability_values(spec.group))
    m = _diff(study, spec.a, spec.b, _stability_values(spec.group), null=STABILITY_MARGIN)
    la, lb = "+".join(spec.a), "+".join(spec.b)
    text = f"{la} - {lb}{_g(spec)}: instability above the noise floor {_dtext(d)}"
    if not d.decides:
        return Part(UNDECIDED, f"{text} -> undecided: {d.n} seeds < {stats.MIN_SEEDS}")
    if d.low > 0:
        return Part(CONTRADICTED, f"{text} -> {la} less stable", d.p)
    if d.high < STABILITY_MARGIN:
        return Part(HOLDS, f"{text} -> not less stable (below the +{STABILITY_MARGIN} margin, p {m.p:.3f})", m.p)
    return Part(UNDECIDED, f"{text} -> undecided: cannot exclude an increase of {STABILITY_MARGIN}", min(d.p, m.p))


def _converges_less_often(study: Study, spec: PartSpec, level: float) -> Part:
    if (miss := _missing(study, [*spec.a, *spec.b])) is not None:
        return miss
    d = _diff(study, spec.a, spec.b, lambda s: converged(s, level, spec.group).astype(float))
    na, nb = (sum(study.sums[x].n for x in xs) for xs in (spec.a, spec.b))
    part = _direction(d, -1, "A converges more often", "A converges less often", na, nb)
    part.evidence = (
        f"{'+'.join(spec.a)} - {'+'.join(spec.b)}{_g(spec)}: fraction of seeds converging {_dtext(d)} -> "
        f"{part.evidence}"
    )
    return part


def _counts(name: str) -> float:
    digits = "".join(c for c in name.split("-")[0] if c.isdigit())
    return float(digits) if digits else math.nan


def _trend(study: Study, spec: PartSpec, level: float) -> Part:
    if (miss := _missing(study, spec.a)) is not None:
        return miss
    x = np.array([_counts(n) for n in spec.a])
    if not np.isfinite(x).all() or len(set(x)) < 2:
        return Part(NOT_TESTED, f"{', '.join(spec.a)}: no robot counts in the names")
    w = (x - x.mean()) / np.sum((x - x.mean()) ** 2)  # least-squares slope through the scenario means
    sums = [study.sums[n] for n in spec.a]
    d = stats.contrast([s.success(spec.group) for s in sums], w, study.reps,
                       n_level=min(s.n for s in sums))  # fmt: skip
    per10 = stats.Difference(10 * d.value, 10 * d.low, 10 * d.high, d.n, d.method, d.p)
    text = f"{' / '.join(spec.a)}{_g(spec)}: final success slope per 10 robots {per10.text()} (p {d.p:.3f})"
    if not d.decides:
        return Part(UNDECIDED, f"{text} -> undecided: {d.n} seeds < {stats.MIN_SEEDS}")
    if d.sign:
        return Part(HOLDS, f"{text} -> the count matters ({'rises' if d.sign > 0 else 'falls'} with it)", d.p)
    return Part(UNDECIDED, f"{text} -> no trend detected at this sample size", d.p)


def _steps(n: float) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k" if n >= 1e4 else f"{n:,.0f}"


RULES: dict[str, Rule] = {
    "converges": Rule(
        '**"S converges"**: a seed converges when its final success in the group (*both groups*: in the clean '
        "and in the perturbed group, each) is >= the level and its "
        "training curve (all robots) has plateaued (the last window's mean exceeds the window before by less "
        f"than {PLATEAU_RISE}; without curves the level alone). The part holds when the 95 % Wilson interval of the "
        f"fraction of converging seeds lies above {CONVERGE_FRACTION} (at 10 seeds 9 or 10, at 5 all 5); it is "
        f"contradicted when the interval lies below {CONVERGE_FRACTION} and `base` converges (when run: else "
        "the failure is the learner's and the part is undecided). p: the score test against "
        f"{CONVERGE_FRACTION}.",
        lambda s: f"{s.a[0]}{_g(s)} converges",
        _converges,
    ),
    "not_converges": Rule(
        '**"S does not converge"**: the same count; holds when its interval lies below '
        f"{CONVERGE_FRACTION} and base converges, contradicted when it lies above.",
        lambda s: f"{s.a[0]}{_g(s)} does not converge",
        _not_converges,
    ),
    "hurts_more": Rule(
        '**"A hurts more than B"** (pooled: each scenario of A and of B weighing equally): the interval of '
        "mean final success A - B lies below 0 (contradicted: above 0; else "
        f"*{NO_DIFFERENCE}*). Seed-paired when A and B hold the same seeds.",
        lambda s: f"{'+'.join(s.a)} below {'+'.join(s.b)}{_g(s)}",
        _hurts_more,
    ),
    "less_stable": Rule(
        "**\"A is less stable than B\"**: the interval of A's mean instability above the noise floor minus B's "
        "lies above 0 (contradicted: below 0).",
        lambda s: f"{'+'.join(s.a)} less stable than {'+'.join(s.b)}{_g(s)}",
        _less_stable,
        curves=True,
    ),
    "not_less_stable": Rule(
        '**"A is not less stable than B"**: holds when the interval of that difference lies below '
        f"+{STABILITY_MARGIN} (p: against +{STABILITY_MARGIN}), contradicted when it lies above 0.",
        lambda s: f"{'+'.join(s.a)} not less stable than {'+'.join(s.b)}{_g(s)}",
        _not_less_stable,
        curves=True,
    ),
    "converges_less_often": Rule(
        '**"A converges less often than B"**: the interval of the difference of the fractions of seeds '
        "that converge lies below 0 (contradicted: above 0).",
        lambda s: f"{'+'.join(s.a)} converges less often than {'+'.join(s.b)}{_g(s)}",
        _converges_less_often,
    ),
    "trend": Rule(
        '**"The number of perturbed robots matters"**: the least-squares slope of mean final success over '
        "the scenarios' robot counts (read from their names: 5 / 15 / 25) has an interval that excludes 0 "
        "(a contrast of the scenario means, each scenario's seeds resampled apart). A slope of 0 cannot "
        f"confirm that the count does not matter: then the part is *{UNDECIDED}*, never contradicted.",
        lambda s: f"success trend over {' / '.join(s.a)}{_g(s)}",
        _trend,
    ),
    "converges_from_bad_start": Rule(
        '**"S converges from disadvantageous initial conditions"**: the converges rule on the half of S\'s '
        "seeds (n // 2, ties by seed) whose *initial policy* (the step-0 networks, rebuilt from the seed and "
        "evaluated by `kuka_mjx.evaluate --initial` into initial.json) scores least.",
        lambda s: f"{s.a[0]}{_g(s)}'s worst-starting seeds converge",
        _bad_start,
        curves=True,
    ),
}
