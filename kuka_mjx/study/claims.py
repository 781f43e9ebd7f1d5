"""The paper's claims as data: each claim is a list of parts, each part one rule applied to named scenarios.

A `Claim` holds its id, the paper's statement and its `PartSpec`s; a `PartSpec` names a rule of
`RULES` (what is measured, which comparison, which test) and the scenarios it reads. The report
evaluates every claim of `CLAIMS` plus any registered with `register` or read from a claims file
(`load_claims`, `sweeps.report --claims FILE`), and writes the verdict rule from the rules the
claims use, so a user's study gets the same rules without editing the report's code:

    [{"id": "U1", "statement": "OF5's perturbed robots converge.",
      "parts": [{"rule": "converges", "a": ["OF5"], "group": "perturbed"}]}]

Every decided part carries the p-value of its decision; the claims table is one family,
corrected by Benjamini-Hochberg (the verdict) and by Holm (the stricter reading): a part decided
at 5 % uncorrected but not after correction is undecided in that corrected verdict; all three
verdicts are shown.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kuka_mjx import runs as run_io
from kuka_mjx.study import stats
from kuka_mjx.study.results import INITIAL as INITIAL_FILE
from kuka_mjx.study.results import Study, Summary

SUCCESS_MIN = 0.8  # a seed converges: final success (its group) >= this, and its curve has plateaued
SENSITIVITY = (0.7, 0.8, 0.9)  # every verdict is also shown at these levels
PLATEAU_RISE = 0.1  # plateau: the last window's mean success exceeds the window before by less than this
CONVERGE_FRACTION = 0.5  # "S converges": the Wilson interval of its converging seeds' fraction lies above this
LAST_FRACTION = 0.2  # the last ceil(0.2 n) training evaluations (at least 2)
STABILITY_MARGIN = 0.02  # "A is not less stable than B": A's instability exceeds B's by less than this
REPRODUCED, PARTLY, NOT_REPRODUCED, UNDECIDED, NOT_TESTED = (
    "reproduced", "partly", "not reproduced", "undecided", "not tested",
)  # fmt: skip
HOLDS, CONTRADICTED = "holds", "contradicted"
NO_DIFFERENCE = "no difference detected at this sample size"
GROUPS = ("all", "clean", "perturbed")
BOTH = "both"  # "converges" per seed in every group at once: "a policy that works for both subsets"
_TWO_SIDED = ("hurts_more", "less_stable", "not_less_stable", "converges_less_often")  # rules that need b


# -- the entries ---------------------------------------------------------------------------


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


@dataclasses.dataclass(frozen=True)
class Claim:
    id: str
    statement: str
    parts: tuple[PartSpec, ...]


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


@dataclasses.dataclass
class ClaimResult:
    id: str
    statement: str
    parts: list[Part]
    specs: tuple[PartSpec, ...] = ()

    @staticmethod
    def _verdict(outcomes: Sequence[str]) -> str:
        tested = [o for o in outcomes if o != NOT_TESTED]
        if not tested:
            return NOT_TESTED
        if all(o == HOLDS for o in tested):
            return REPRODUCED if len(tested) == len(outcomes) else PARTLY
        if HOLDS in tested:
            return PARTLY
        return NOT_REPRODUCED if CONTRADICTED in tested else UNDECIDED

    @property
    def verdict(self) -> str:
        """The verdict after Benjamini-Hochberg over the claims table's parts."""
        return self._verdict([p.corrected or p.outcome for p in self.parts])

    @property
    def holm(self) -> str:
        """The verdict after Holm (family-wise) over the claims table's parts."""
        return self._verdict([p.holm or p.outcome for p in self.parts])

    @property
    def uncorrected(self) -> str:
        return self._verdict([p.outcome for p in self.parts])


# -- measurements --------------------------------------------------------------------------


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


# -- the paper's claims --------------------------------------------------------------------

COUNTS = (5, 15, 25)
VARIABLE = tuple(f"{k}{n}" for k in ("IV", "OV") for n in COUNTS)
FIXED = tuple(f"{k}{n}" for k in ("IF", "OF") for n in COUNTS)
ACTUATION_VS_SENSING = [("O" + i[1:], i) for i in [f"I{k}{n}" for k in "FV" for n in COUNTS]] + [
    ("OF15-large", "IF15-large"),
    ("OF25-multi", "IF25-multi"),
]


def _p(rule: str, a: Sequence[str] | str, b: Sequence[str] | str = (), group: str = "all") -> PartSpec:
    a = (a,) if isinstance(a, str) else tuple(a)
    b = (b,) if isinstance(b, str) else tuple(b)
    return PartSpec(rule, a, b, group)


CLAIMS: list[Claim] = [
    Claim("C1", "Without perturbations (base) the shared policy converges.", (_p("converges", "base"),)),
    Claim(
        "C2",
        "With fixed sensing errors (IF5, IF15, IF25) the network always converges.",
        tuple(_p("converges", n) for n in ("IF5", "IF15", "IF25")),
    ),
    Claim(
        "C3",
        "Variable sensing errors on 15 or 25 robots converge less stably (IV15/IV25 vs IF15/IF25 and vs base).",
        tuple(_p("less_stable", f"IV{n}", b) for n in (15, 25) for b in (f"IF{n}", "base")),
    ),
    Claim(
        "C4",
        "Small fixed actuation errors converge: OF5 and OF25, and OF15 at the small (0.005 m) magnitude on a "
        "policy that works for both subsets (a seed converges when both its groups do).",
        tuple(_p("converges", n, group=BOTH) for n in ("OF5", "OF25", "OF15")),
    ),
    Claim(
        "C5",
        "With large (0.015) fixed errors on half the robots, sensing (IF15-large) converges, actuation (OF15-large) "
        "does not.",
        (_p("converges", "IF15-large"), _p("not_converges", "OF15-large")),
    ),
    Claim(
        "C6",
        "With a different error on each of 25 robots (IF25-multi, OF25-multi) the system does not converge.",
        tuple(_p("not_converges", n) for n in ("IF25-multi", "OF25-multi")),
    ),
    Claim(
        "C7",
        "Actuation errors hurt more than sensing errors (all O* pooled vs the I* with the same count and "
        "magnitude, then each pair).",
        (_p("hurts_more", [a for a, _ in ACTUATION_VS_SENSING], [b for _, b in ACTUATION_VS_SENSING]),)
        + tuple(_p("hurts_more", a, b) for a, b in ACTUATION_VS_SENSING),
    ),
    Claim(
        "C8",
        "Variable perturbations (IV, OV) induce less stable convergence than fixed ones (IF, OF) and have the most "
        "effect on the ability to converge (Sec. V; conclusion).",
        (_p("less_stable", VARIABLE, FIXED), _p("converges_less_often", VARIABLE, FIXED)),
    ),
    Claim(
        "C9",
        "With variable sensing errors the network still converges (IV5, IV15, IV25); only large fractions "
        "(IV15: 50 %, IV25: 83 %) are more unstable, so IV5 is not less stable than base.",
        tuple(_p("converges", n) for n in ("IV5", "IV15", "IV25")) + (_p("not_less_stable", "IV5", "base"),),
    ),
    Claim(
        "C10",
        "As the two subsets' behaviour diverges the performance drops: OF15-large (0.015 m) below OF15 (0.005 m).",
        (_p("hurts_more", "OF15-large", "OF15"),),
    ),
    Claim(
        "C11",
        "OF15 (a small fixed actuation error on half the robots) converges even when the initial conditions are "
        "disadvantageous: its seeds whose initial policy is worst converge.",
        (_p("converges_from_bad_start", "OF15"),),
    ),
    Claim(
        "C12",
        "Half the robots perturbed is the worst case: K15 ends below K5 and below K25, for each kind K.",
        tuple(_p("hurts_more", f"{k}15", f"{k}{n}") for k in ("IF", "IV", "OF", "OV") for n in (5, 25)),
    ),
    Claim(
        "C13",
        "The number of perturbed robots matters: final success trends with the count (5 / 15 / 25), per kind.",
        tuple(_p("trend", [f"{k}{n}" for n in COUNTS]) for k in ("IF", "IV", "OF", "OV")),
    ),
]

_USER: list[Claim] = []


def register(claim: Claim) -> Claim:
    """Add a claim to every later report (after the paper's); returns it."""
    if any(c.id == claim.id for c in (*CLAIMS, *_USER)):
        raise ValueError(f"claim {claim.id!r} exists already")
    _USER.append(claim)
    return claim


def unregister(claim_id: str) -> None:
    _USER[:] = [c for c in _USER if c.id != claim_id]


def registered() -> list[Claim]:
    return [*CLAIMS, *_USER]


def claim_from_dict(d: dict[str, Any]) -> Claim:
    """A claim from a JSON entry: {"id", "statement", "parts": [{"rule", "a", "b"?, "group"?}]}."""
    if not isinstance(d, dict) or not {"id", "statement", "parts"} <= set(d):
        raise ValueError('a claim needs "id", "statement" and "parts"')
    parts = []
    for p in d["parts"]:
        if not isinstance(p, dict) or "rule" not in p or "a" not in p:
            raise ValueError(f'claim {d["id"]}: a part needs "rule" and "a"')
        parts.append(_p(str(p["rule"]), p["a"], p.get("b", ()), str(p.get("group", "all"))))
    if not parts:
        raise ValueError(f"claim {d['id']}: no parts")
    return Claim(str(d["id"]), str(d["statement"]), tuple(parts))


def load_claims(path: Path) -> list[Claim]:
    """The claims of a JSON file (a list of claim entries); ValueError with the reason if it is not one."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON claims file ({type(e).__name__}: {e})") from e
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a list of claims")
    try:
        return [claim_from_dict(d) for d in data]
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from e


# -- evaluation ------------------------------------------------------------------------------


def evaluate(study: Study, claims: Sequence[Claim] | None = None, level: float = SUCCESS_MIN) -> list[ClaimResult]:
    """Every claim's parts at the convergence `level`, with Holm's correction over all tested parts."""
    claims = registered() if claims is None else claims
    results = [ClaimResult(c.id, c.statement, [RULES[s.rule].decide(study, s, level) for s in c.parts], c.parts)
               for c in claims]  # fmt: skip
    parts = [p for r in results for p in r.parts]
    raw = [p.p for p in parts]
    for p, q_bh, q_holm in zip(parts, stats.bh(raw), stats.holm(raw)):
        p.p_bh, p.p_holm = float(q_bh), float(q_holm)
        decided = p.outcome in (HOLDS, CONTRADICTED) and p.tested
        p.corrected = UNDECIDED if decided and not q_bh < stats.ALPHA else p.outcome
        p.holm = UNDECIDED if decided and not q_holm < stats.ALPHA else p.outcome
    return results


def rule_text(claims: Sequence[Claim]) -> str:
    """The verdict rule's words for the rules these claims use, in RULES' order."""
    used = {s.rule for c in claims for s in c.parts}
    return "\n".join(f"- {RULES[name].text}" for name in RULES if name in used)


def part(study: Study, rule: str, a: Sequence[str] | str, b: Sequence[str] | str = (), group: str = "all",
         level: float = SUCCESS_MIN) -> Part:  # fmt: skip
    """One part decided on its own (uncorrected): `part(study, "converges", "OF15", group="perturbed")`."""
    spec = _p(rule, a, b, group)
    return RULES[rule].decide(study, spec, level)
