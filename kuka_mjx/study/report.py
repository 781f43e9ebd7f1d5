"""Turn a sweep's results into REPORT.md: intervals over seeds, comparisons, the paper's claims, figures.

    python -m sweeps.report RESULTS_DIR [--reps N]

Reads every complete run directory under RESULTS_DIR (config.json, metrics.csv, and final.json
or metrics that reach the run's step budget)
and, when there is one, RESULTS_DIR/evaluations.json: the final policies re-evaluated on many
more episodes (`python -m kuka_mjx.evaluate RESULTS_DIR/*/ --json RESULTS_DIR/evaluations.json`,
600 episodes at --episodes 20). A scenario's final success is read from those re-evaluations
when every one of its runs has one at its final step, else from the runs' last training
evaluation; the report says which. A directory that holds only evaluations.json (no run
directories) is reported from it alone: final success only, no curves.

Writes there REPORT.md and figures: fig2_score / fig2_success (base + IF/IV/OF/OV x 5/15/25,
laid out like the paper's Fig. 2), fig3_* (the four cases of Fig. 3), other_* (any other
scenarios), each panel the clean and the perturbed group's mean over seeds with its 95 %
bootstrap band; final_success.png (each scenario's mean and IQM with intervals, per group);
profiles.png (rliable performance profiles of final success, clean and perturbed apart).

Every claim of the paper's Sec. V and conclusion is split into parts, each decided by a rule
written into the report before any number (VERDICT_RULE) with its uncertainty inside it:
a part holds, is contradicted, or is undecided at this sample size. Statistics: study/stats.py.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import cli, stop
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.rundir import replace_atomic, write_atomic
from kuka_mjx.study import stats

GROUPS = ("all", "clean", "perturbed")

# -- the verdict rule: constants, then the words that go into the report --------------------

SUCCESS_MIN = 0.8  # a seed converges: its final success (all robots) >= this
CONVERGE_FRACTION = 0.5  # "S converges": the Wilson interval of its converging seeds' fraction lies above this
LAST_FRACTION = 0.2  # instability: the last ceil(0.2 n) evaluations (at least 2); start: the first as many
STABILITY_MARGIN = 0.02  # "A is not less stable than B": A's instability exceeds B's by less than this
REPRODUCED, PARTLY, NOT_REPRODUCED, UNDECIDED, NOT_TESTED = (
    "reproduced", "partly", "not reproduced", "undecided", "not tested",
)  # fmt: skip
HOLDS, CONTRADICTED = "holds", "contradicted"  # a part's outcome; or UNDECIDED / NOT_TESTED
NO_DIFFERENCE = "no difference detected at this sample size"

VERDICT_RULE = f"""\
Fixed before the numbers below and applied by `kuka_mjx/study/report.py`; the statistics are
`kuka_mjx/study/stats.py`'s.

**Measurements, one value per seed.**
- *Final success*: the fraction of successful episodes of the final policy over all robots
  (`all`; the tables also give `clean` and `perturbed`). Read from the re-evaluation in
  `evaluations.json` when every seed of the scenario has one at its final step (600 episodes at
  `--episodes 20`), else from the run's last training evaluation (`eval_episodes` per robot);
  the *source* column says which.
- *A seed converges* when its final success is >= {SUCCESS_MIN}.
- *Instability*: the std of `all_success` over the last {LAST_FRACTION:.0%} of the training evaluations
  (the last ceil({LAST_FRACTION} n), at least 2). It includes the training evaluations' binomial noise.
- *Start*: the mean `all_success` over the first {LAST_FRACTION:.0%} of the evaluations (as many as
  above). A seed *starts at a disadvantage* when it is in the lower half of its scenario's seeds
  by start (the n // 2 lowest; ties by seed number).

**Intervals.** 95 % percentile bootstrap intervals over seeds, *expanded* for small samples
(read at the level 1 - 2 Phi(-sqrt(n / (n - 1)) t(0.975, n - 1)) of the bootstrap distribution,
98.3 % at 10 seeds): the plain percentile interval false-alarmed on 8-11 % of null comparisons
at 10 seeds instead of 5 %. A scenario's mean and IQM by rliable (stratified bootstrap, each
scenario's seeds resampled on their own); a difference *A - B* of means by `scipy.stats.bootstrap`,
A's and B's seeds resampled independently (stratified by scenario when A or B pools several,
each scenario weighing equally). Not paired by seed: seed k starts from the same networks in
every scenario, but a perturbation changes every trajectory from the first step on. **No rule
decides with fewer than {stats.MIN_SEEDS} seeds in a scenario it reads** (at 3 seeds no bootstrap
or permutation test can hold 5 %; pooling 8 scenarios of 3 seeds, the comparison false-alarmed on
8 % of null sets): such a part is *{UNDECIDED}*. Each part is tested at 95 %
on its own; nothing corrects for the number of parts.

**Parts.** Each part *{HOLDS}*, is *{CONTRADICTED}*, is *{UNDECIDED}* (the interval does not
decide, or too few seeds) or is *{NOT_TESTED}* (a scenario, or the learning curves, missing).
- **"S converges"** holds when the 95 % Wilson interval of the fraction of S's seeds that
  converge lies above {CONVERGE_FRACTION} (most seeds converge: at 10 seeds, 9 or 10 of them; at 5, all 5);
  it is contradicted when the interval lies below {CONVERGE_FRACTION} (at 10 seeds: 0 or 1 converge) **and
  `base` converges** (when `base` was run): if `base` does not converge by the same rule, a failure
  is the learner's, not the perturbation's, and the part is undecided. Seeds are counted, not
  averaged: a mean's bootstrap interval over 10 skewed seeds (most near 1, a few far lower) lay
  wholly above the true mean on 8.5 % of synthetic sets instead of 2.5 %, while the count's
  chance to say "converges" when only half the seeds do is 1.1 % at 10 seeds (3.1 % at 5).
- **"S does not converge"** holds when that interval lies below {CONVERGE_FRACTION} and `base` converges
  (when run); contradicted when it lies above {CONVERGE_FRACTION}; undecided otherwise.
- **"A hurts more than B"** (final success; relative to `base` the same test, since base cancels
  out of (A - base) - (B - base)): holds when the interval of A - B lies below 0, contradicted
  when it lies above 0, otherwise *{NO_DIFFERENCE} (n seeds)*.
- **"A is less stable than B"**: the interval of A's mean instability minus B's lies above 0
  (contradicted: below 0). **"A is not less stable than B"**: holds when that interval lies
  below +{STABILITY_MARGIN}, contradicted when it lies above 0.
- **"A converges less often than B"**: the interval of the difference of the fractions of
  seeds that converge lies below 0 (contradicted: above 0).

**Claims.** *{REPRODUCED}*: every part holds. *{PARTLY}*: some hold, or all tested parts hold
but some were not tested. *{NOT_REPRODUCED}*: none holds and at least one is contradicted.
*{UNDECIDED}*: none holds and none is contradicted. *{NOT_TESTED}*: no part could be tested.
"""

FIG2_ROWS = ("IF", "IV", "OF", "OV")
FIG2_COUNTS = (5, 15, 25)
FIG2 = ("base",) + tuple(f"{k}{n}" for k in FIG2_ROWS for n in FIG2_COUNTS)
FIG3 = ("IF15-large", "OF15-large", "OF25-multi", "IF25-multi")  # the paper's panel order (a)-(d)
VARIABLE = tuple(f"{k}{n}" for k in ("IV", "OV") for n in FIG2_COUNTS)
FIXED = tuple(f"{k}{n}" for k in ("IF", "OF") for n in FIG2_COUNTS)


# -- loading --------------------------------------------------------------------------------


@dataclasses.dataclass
class RunData:
    """One run's config and learning curves (one entry per evaluation; none if read from evaluations)."""

    name: str
    config: TrainConfig
    complete: bool
    metrics: dict[str, np.ndarray]
    magnitudes: str = "paper"  # the magnitude set (TrainConfig.magnitudes; "paper" before it existed)
    recorded: bool = True  # False: known only from evaluations.json (no config.json, no curves)

    @property
    def steps(self) -> np.ndarray:
        return self.metrics.get("env_steps", np.array([]))

    @property
    def has_curves(self) -> bool:
        return len(self.steps) > 0


class ReportError(Exception):
    """A results directory whose files cannot be read as asked."""


EVALUATIONS = "evaluations.json"  # kuka_mjx.evaluate --json output, optional


def _magnitudes(run_dir: Path, config: TrainConfig) -> str:
    """The run's magnitude set: TrainConfig.magnitudes where it exists, else config.json's, else "paper"."""
    try:
        return str(config.get("magnitudes"))
    except KeyError:
        pass
    raw = json.loads((run_dir / "config.json").read_text()).get("config", {})
    for part in (raw, raw.get("env") or {}, raw.get("ppo") or {}):
        if isinstance(part, dict) and "magnitudes" in part:
            return str(part["magnitudes"])
    return "paper"


def _set_matters(config: TrainConfig) -> bool:
    """Whether the run's magnitude set changes its scenario (an unbuildable one counts as changed)."""
    try:
        return pert.differs_between_sets(config.scenario, config.robots, config.magnitude)
    except ValueError:
        return True


def load_runs(results: Path) -> list[RunData]:
    """Every run directory under `results` (any directory with config.json and metrics.csv)."""
    runs = []
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        if not ((d / "config.json").is_file() and (d / "metrics.csv").is_file()):
            continue
        try:  # the report reads the evaluations; older files lack later training fields (the losses)
            with open(d / "metrics.csv", newline="") as f:
                text = f.read()
            if not run_io.is_complete(d) and not text.endswith("\n"):
                # a row cut off mid-append (a kill) in a run still training: dropped, as a resume drops it
                text = text[: text.rfind("\n") + 1]
            rows = list(csv.DictReader(io.StringIO(text, newline="")))
            metrics = {k: np.array([float(r[k]) for r in rows]) for k in ("env_steps", *run_io.EVAL_FIELDS)}
        except (OSError, csv.Error, KeyError, TypeError, ValueError) as e:  # ValueError: bad UTF-8 too
            raise ReportError(f"{d / 'metrics.csv'}: unreadable ({type(e).__name__}: {e})") from e
        try:
            config = run_io.config_from_json(d)
        except (OSError, KeyError, TypeError, ValueError) as e:
            raise ReportError(f"{d / 'config.json'} is corrupt ({type(e).__name__}: {e})") from e
        # complete: final.json, or (a run copied without it, as under docs/) curves that reach the budget
        steps = metrics["env_steps"]
        if run_io.is_complete(d) and len(steps) == 0:
            raise ReportError(f"{d / 'metrics.csv'} has no rows, but the run is complete (final.json)")
        complete = run_io.is_complete(d) or (len(steps) > 0 and steps[-1] >= config.total_steps)
        runs.append(RunData(d.name, config, complete, metrics, _magnitudes(d, config)))
    return runs


def _read_evaluations(results: Path) -> list[dict]:
    path = results / EVALUATIONS
    if not path.is_file():
        return []
    try:
        rows = json.loads(path.read_text())
        for r in rows:  # the fields every row must have, of the right types
            _ = [str(r["run"]), int(r["env_steps"])] + [(float(r[g]["success"]), int(r[g]["episodes"])) for g in GROUPS]
        return rows
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise ReportError(f"{path} is not kuka_mjx.evaluate --json output ({type(e).__name__}: {e})") from e


def load_evaluations(results: Path, runs: Sequence[RunData]) -> dict[str, dict]:
    """`kuka_mjx.evaluate` rows by run name, for the runs whose final checkpoint they evaluated.

    A row of another step count (the run was resumed or retrained since) is left out.
    """
    by_name = {Path(r["run"]).name: r for r in _read_evaluations(results)}
    final = {r.name: int(r.steps[-1]) for r in runs if r.complete and r.has_curves}
    final |= {r.name: int(by_name[r.name]["env_steps"]) for r in runs if not r.recorded and r.name in by_name}
    return {n: r for n, r in by_name.items() if final.get(n) == int(r["env_steps"])}


def runs_from_evaluations(results: Path) -> list[RunData]:
    """Runs known only from evaluations.json, named `<scenario>-s<seed>` (others are skipped)."""
    runs = []
    for row in _read_evaluations(results):
        name = Path(row["run"]).name
        scenario, sep, seed = name.rpartition("-s")
        if not sep or not seed.isdigit():
            continue
        try:
            config = TrainConfig.of(scenario=scenario, seed=int(seed))
            config.make_scenario()
        except (ValueError, TypeError):
            continue
        runs.append(RunData(name, config, True, {}, "paper", recorded=False))
    return runs


# -- per-scenario summary -------------------------------------------------------------------


def _last(x: np.ndarray) -> np.ndarray:
    n = len(x)
    k = min(n, max(2, math.ceil(LAST_FRACTION * n)))
    return x[-k:]


def _first(x: np.ndarray) -> np.ndarray:
    n = len(x)
    k = min(n, max(2, math.ceil(LAST_FRACTION * n)))
    return x[:k]


@dataclasses.dataclass
class Final:
    """One seed's final measurement, per group: success, score, episodes, and where it came from."""

    success: dict[str, float]
    score: dict[str, float]
    episodes: dict[str, int]
    source: str  # "re-evaluated" or "training"


def _final_from_training(run: RunData) -> Final:
    sizes = run_io.group_sizes(run.config)
    return Final(
        success={g: float(run.metrics[f"{g}_success"][-1]) for g in GROUPS},
        score={g: float(run.metrics[f"{g}_score"][-1]) for g in GROUPS},
        episodes={g: sizes[g] * run.config.eval_episodes for g in GROUPS},
        source="training",
    )


def _final_from_evaluation(row: dict) -> Final:
    return Final(
        success={g: float(row[g]["success"]) for g in GROUPS},
        score={g: float(row[g].get("score", math.nan)) for g in GROUPS},
        episodes={g: int(row[g]["episodes"]) for g in GROUPS},
        source="re-evaluated",
    )


@dataclasses.dataclass
class Summary:
    """One scenario over its complete seeds; every per-seed array is indexed like `seeds`."""

    scenario: str
    runs: list[RunData]
    finals: list[Final]

    @property
    def seeds(self) -> list[int]:
        return [r.config.seed for r in self.runs]

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def source(self) -> str:
        return self.finals[0].source if self.finals else "—"

    @property
    def has_curves(self) -> bool:
        return all(r.has_curves for r in self.runs)

    def success(self, group: str = "all") -> np.ndarray:
        return np.array([f.success[group] for f in self.finals])

    def score(self, group: str = "all") -> np.ndarray:
        return np.array([f.score[group] for f in self.finals])

    @property
    def converged(self) -> np.ndarray:
        return self.success() >= SUCCESS_MIN

    def _curve(self, key: str, f: Callable[[np.ndarray], float]) -> np.ndarray:
        if not self.has_curves:
            return np.full(self.n, math.nan)
        return np.array([f(r.metrics[key]) for r in self.runs])

    @property
    def instability(self) -> np.ndarray:
        return self._curve("all_success", lambda x: float(np.std(_last(x))))

    @property
    def start(self) -> np.ndarray:
        return self._curve("all_success", lambda x: float(np.mean(_first(x))))

    @property
    def steps_to_90(self) -> list[int | None]:
        out = []
        for r in self.runs:
            hit = np.nonzero(r.metrics["all_success"] >= 0.9)[0] if r.has_curves else []
            out.append(int(r.steps[hit[0]]) if len(hit) else None)
        return out


def _order(names: set[str]) -> list[str]:
    return [s for s in FIG2 + FIG3 if s in names] + sorted(s for s in names if s not in FIG2 + FIG3)


def summarize(runs: Sequence[RunData], evals: dict[str, dict] | None = None) -> dict[str, Summary]:
    """Complete runs grouped by scenario (paper order first, then the rest by name).

    A scenario's finals are its re-evaluations when `evals` has every one of its runs, else
    its runs' last training evaluations.
    """
    evals = evals or {}
    by_scenario: dict[str, list[RunData]] = {}
    for r in runs:
        if r.complete and (r.has_curves or r.name in evals):
            by_scenario.setdefault(r.config.scenario, []).append(r)
    out = {}
    for s in _order(set(by_scenario)):
        rs = sorted(by_scenario[s], key=lambda r: r.config.seed)
        if all(r.name in evals for r in rs):
            finals = [_final_from_evaluation(evals[r.name]) for r in rs]
        elif all(r.has_curves for r in rs):
            finals = [_final_from_training(r) for r in rs]
        else:  # known only from evaluations, some of them stale: keep the ones we can read
            rs = [r for r in rs if r.has_curves or r.name in evals]
            finals = [_final_from_evaluation(evals[r.name]) for r in rs]
        out[s] = Summary(s, rs, finals)
    return out


# -- the study's estimates, and the claims ----------------------------------------------------


@dataclasses.dataclass
class Study:
    """The summaries and every scenario's interval estimates, by (scenario, group, metric)."""

    sums: dict[str, Summary]
    est: dict[tuple[str, str, str], dict[str, stats.Estimate]]
    reps: int

    @classmethod
    def of(cls, sums: dict[str, Summary], reps: int = stats.REPS) -> Study:
        samples = {(s, g, m): getattr(x, m)(g) for s, x in sums.items() for g in GROUPS for m in ("success", "score")}
        return cls(sums, stats.estimates(samples, reps=reps), reps)

    def final(self, name: str, group: str = "all") -> stats.Estimate:
        return self.est[(name, group, "success")]["mean"]

    def compare(self, a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> stats.Difference:
        return stats.compare(a, b, reps=self.reps)


@dataclasses.dataclass
class Part:
    """One checkable piece of a claim."""

    outcome: str  # HOLDS, CONTRADICTED, UNDECIDED or NOT_TESTED
    evidence: str


@dataclasses.dataclass
class ClaimResult:
    id: str
    statement: str
    parts: list[Part]

    @property
    def verdict(self) -> str:
        outcomes = [p.outcome for p in self.parts]
        tested = [o for o in outcomes if o != NOT_TESTED]
        if not tested:
            return NOT_TESTED
        if all(o == HOLDS for o in tested):
            return REPRODUCED if len(tested) == len(outcomes) else PARTLY
        if HOLDS in tested:
            return PARTLY
        return NOT_REPRODUCED if CONTRADICTED in tested else UNDECIDED


def _missing(study: Study, names: Sequence[str], curves: bool = False) -> Part | None:
    gone = [x for x in names if x not in study.sums]
    if gone:
        return Part(NOT_TESTED, f"{', '.join(names)}: {', '.join(gone)} not run")
    if curves:
        flat = [x for x in names if not study.sums[x].has_curves]
        if flat:
            return Part(NOT_TESTED, f"{', '.join(names)}: no learning curves for {', '.join(flat)}")
    return None


def _conv_text(converged: np.ndarray, mean: stats.Estimate, label: str) -> str:
    k, n = int(converged.sum()), len(converged)
    lo, hi = stats.wilson(k / n, n) if n else (math.nan, math.nan)
    return f"{label}: {k}/{n} seeds converge (Wilson [{lo:.2f}, {hi:.2f}]); mean final success {mean.text()}"


def _too_few(e_or_d: stats.Estimate | stats.Difference) -> str:
    return f"undecided: {e_or_d.n} seeds < {stats.MIN_SEEDS}"


def _base_outcome(study: Study) -> str | None:
    """converges(base)'s outcome, or None when base was not run."""
    if "base" not in study.sums:
        return None
    return _converges(study, "base").outcome


def _converges(
    study: Study, name: str, negate: bool = False, subset: np.ndarray | None = None, label: str | None = None
) -> Part:
    """ "S converges" (negate: "S does not converge"): the Wilson interval of the fraction of S's
    seeds that converge, above (below) CONVERGE_FRACTION; a failure counts only if base converges."""
    if (miss := _missing(study, [name], curves=subset is not None)) is not None:
        return miss
    s = study.sums[name]
    label = label or name
    if subset is None:
        mean, converged = study.final(name), s.converged
    else:
        x = s.success()[subset]
        mean, converged = stats.estimates({0: x}, reps=study.reps)[0]["mean"], x >= SUCCESS_MIN
    n = len(converged)
    text = _conv_text(converged, mean, label)
    if n < stats.MIN_SEEDS:
        return Part(UNDECIDED, f"{text} -> undecided: {n} seeds < {stats.MIN_SEEDS}")
    lo, hi = stats.wilson(converged.mean(), n)
    base = None if name == "base" else _base_outcome(study)
    if lo > CONVERGE_FRACTION:
        return Part(CONTRADICTED if negate else HOLDS, f"{text} -> converges")
    if hi < CONVERGE_FRACTION and (base is None or base == HOLDS):
        return Part(HOLDS if negate else CONTRADICTED, f"{text} -> does not converge")
    if hi < CONVERGE_FRACTION:
        return Part(UNDECIDED, f"{text} -> does not converge, but neither does base (base: {base})")
    return Part(UNDECIDED, f"{text} -> undecided: the interval contains {CONVERGE_FRACTION}")


def _diff_words(d: stats.Difference, na: int, nb: int, more: str, less: str) -> tuple[str, str]:
    """(outcome for a claim that expects `less`, words)."""
    if not d.decides:
        return UNDECIDED, _too_few(d)
    if d.sign < 0:
        return HOLDS, less
    if d.sign > 0:
        return CONTRADICTED, more
    return UNDECIDED, f"{NO_DIFFERENCE} ({na} vs {nb} seeds)"


def _vs_base(study: Study, names: Sequence[str]) -> str:
    if "base" not in study.sums:
        return ""
    b = study.sums["base"].success()
    parts = [f"{x} - base {study.compare([study.sums[x].success()], [b]).text()}" for x in names if x != "base"]
    return f" ({'; '.join(parts)})" if parts else ""


def _hurts_more(study: Study, a: str, b: str) -> Part:
    """ "A hurts more than B": the CI of mean final success A - B below 0."""
    if (miss := _missing(study, [a, b])) is not None:
        return miss
    sa, sb = study.sums[a], study.sums[b]
    d = study.compare([sa.success()], [sb.success()])
    outcome, words = _diff_words(d, sa.n, sb.n, f"{b} hurts more", f"{a} hurts more")
    return Part(outcome, f"{a} - {b}: final success {d.text()}{_vs_base(study, [a, b])} -> {words}")


def _pooled_hurts_more(study: Study, pairs: Sequence[tuple[str, str]], label: str) -> Part:
    pairs = [(a, b) for a, b in pairs if a in study.sums and b in study.sums]
    if not pairs:
        return Part(NOT_TESTED, f"{label}: no pair run")
    d = study.compare([study.sums[a].success() for a, _ in pairs], [study.sums[b].success() for _, b in pairs])
    na, nb = (sum(study.sums[p[i]].n for p in pairs) for i in (0, 1))
    outcome, words = _diff_words(d, na, nb, "sensing hurts more", "actuation hurts more")
    names = ", ".join(f"{a}/{b}" for a, b in pairs)
    return Part(outcome, f"{label} ({len(pairs)} pairs: {names}): pooled final success {d.text()} -> {words}")


def _less_stable(study: Study, a: str, b: str) -> Part:
    """ "A is less stable than B": the CI of A's mean instability - B's above 0."""
    if (miss := _missing(study, [a, b], curves=True)) is not None:
        return miss
    sa, sb = study.sums[a], study.sums[b]
    d = study.compare([sa.instability], [sb.instability])
    outcome, words = _diff_words(d, sa.n, sb.n, f"{a} less stable", f"{a} more stable")
    outcome = {HOLDS: CONTRADICTED, CONTRADICTED: HOLDS}.get(outcome, outcome)
    return Part(outcome, f"{a} - {b}: instability {d.text()} -> {words}")


def _not_less_stable(study: Study, a: str, b: str) -> Part:
    """ "A is not less stable than B": the CI of the instability difference below +STABILITY_MARGIN."""
    if (miss := _missing(study, [a, b], curves=True)) is not None:
        return miss
    d = study.compare([study.sums[a].instability], [study.sums[b].instability])
    text = f"{a} - {b}: instability {d.text()}"
    if not d.decides:
        return Part(UNDECIDED, f"{text} -> {_too_few(d)}")
    if d.low > 0:
        return Part(CONTRADICTED, f"{text} -> {a} less stable")
    if d.high < STABILITY_MARGIN:
        return Part(HOLDS, f"{text} -> not less stable (below the +{STABILITY_MARGIN} margin)")
    return Part(UNDECIDED, f"{text} -> undecided: cannot exclude an increase of {STABILITY_MARGIN}")


def _pooled(study: Study, a: Sequence[str], b: Sequence[str], what: str, label: str) -> Part:
    """Pooled A vs B on instability ("less stable": A above) or convergence ("converges less": A below)."""
    pairs = [(x, y) for x, y in zip(a, b) if x in study.sums and y in study.sums]
    curves = what == "instability"
    if curves:
        pairs = [(x, y) for x, y in pairs if study.sums[x].has_curves and study.sums[y].has_curves]
    if not pairs:
        return Part(NOT_TESTED, f"{label}: no pair run{' with learning curves' if curves else ''}")

    def values(s: Summary) -> np.ndarray:
        return s.instability if curves else s.converged.astype(float)

    d = study.compare([values(study.sums[x]) for x, _ in pairs], [values(study.sums[y]) for _, y in pairs])
    na, nb = (sum(study.sums[p[i]].n for p in pairs) for i in (0, 1))
    if curves:
        outcome, words = _diff_words(d, na, nb, "variable less stable", "variable more stable")
        outcome = {HOLDS: CONTRADICTED, CONTRADICTED: HOLDS}.get(outcome, outcome)
        quantity = "pooled instability"
    else:
        outcome, words = _diff_words(d, na, nb, "variable converge more often", "variable converge less often")
        quantity = f"pooled fraction of seeds converging (final success >= {SUCCESS_MIN})"
    return Part(outcome, f"{label} ({len(pairs)} pairs): {quantity} {d.text()} -> {words}")


def _converges_from_a_bad_start(study: Study, name: str) -> Part:
    """The converges rule on the lower half of `name`'s seeds by start."""
    if (miss := _missing(study, [name], curves=True)) is not None:
        return miss
    s = study.sums[name]
    order = sorted(range(s.n), key=lambda i: (s.start[i], s.seeds[i]))
    worst = np.array(sorted(order[: s.n // 2]), int)
    starts = ", ".join(f"s{s.seeds[i]} {s.start[i]:.2f}" for i in worst)
    return _converges(study, name, subset=worst, label=f"{name}'s {len(worst)} seeds that start worst ({starts})")


ACTUATION_VS_SENSING = [("O" + i[1:], i) for i in [f"I{k}{n}" for k in "FV" for n in FIG2_COUNTS]] + [
    ("OF15-large", "IF15-large"),
    ("OF25-multi", "IF25-multi"),
]

CLAIMS: tuple[tuple[str, str, Callable[[Study], list[Part]]], ...] = (
    ("C1", "Without perturbations (base) the shared policy converges.", lambda s: [_converges(s, "base")]),
    (
        "C2",
        "With fixed sensing errors (IF5, IF15, IF25) the network always converges.",
        lambda s: [_converges(s, n) for n in ("IF5", "IF15", "IF25")],
    ),
    (
        "C3",
        "Variable sensing errors on 15 or 25 robots converge less stably (IV15/IV25 vs IF15/IF25 and vs base).",
        lambda s: [_less_stable(s, f"IV{n}", b) for n in (15, 25) for b in (f"IF{n}", "base")],
    ),
    (
        "C4",
        "Small fixed actuation errors converge: OF5 and OF25, and OF15 at the small (0.005 m) magnitude.",
        lambda s: [_converges(s, n) for n in ("OF5", "OF25", "OF15")],
    ),
    (
        "C5",
        "With large (0.015) fixed errors on half the robots, sensing (IF15-large) converges, actuation (OF15-large) "
        "does not.",
        lambda s: [_converges(s, "IF15-large"), _converges(s, "OF15-large", negate=True)],
    ),
    (
        "C6",
        "With a different error on each of 25 robots (IF25-multi, OF25-multi) the system does not converge.",
        lambda s: [_converges(s, n, negate=True) for n in ("IF25-multi", "OF25-multi")],
    ),
    (
        "C7",
        "Actuation errors hurt more than sensing errors (all O* pooled vs the I* with the same count and "
        "magnitude, then each pair).",
        lambda s: (
            [_pooled_hurts_more(s, ACTUATION_VS_SENSING, "O* vs I*")]
            + [_hurts_more(s, a, b) for a, b in ACTUATION_VS_SENSING]
        ),
    ),
    (
        "C8",
        "Variable perturbations (IV, OV) induce less stable convergence than fixed ones (IF, OF) and have the most "
        "effect on the ability to converge (Sec. V; conclusion).",
        lambda s: [
            _pooled(s, VARIABLE, FIXED, "instability", "IV/OV vs IF/OF"),
            _pooled(s, VARIABLE, FIXED, "convergence", "IV/OV vs IF/OF"),
        ],
    ),
    (
        "C9",
        "With variable sensing errors the network still converges (IV5, IV15, IV25); only large fractions "
        "(IV15: 50 %, IV25: 83 %) are more unstable, so IV5 is not less stable than base.",
        lambda s: [_converges(s, n) for n in ("IV5", "IV15", "IV25")] + [_not_less_stable(s, "IV5", "base")],
    ),
    (
        "C10",
        "As the two subsets' behaviour diverges the performance drops: OF15-large (0.015 m) below OF15 (0.005 m), "
        "same direction.",
        lambda s: [_hurts_more(s, "OF15-large", "OF15")],
    ),
    (
        "C11",
        "OF15 (a small fixed actuation error on half the robots) converges even when the initial conditions are "
        "disadvantageous: its seeds that start worst converge.",
        lambda s: [_converges_from_a_bad_start(s, "OF15")],
    ),
)


def evaluate_claims(study: Study | dict[str, Summary]) -> list[ClaimResult]:
    if not isinstance(study, Study):
        study = Study.of(study)
    return [ClaimResult(cid, text, parts(study)) for cid, text, parts in CLAIMS]


# -- figures --------------------------------------------------------------------------------


def _curve_matrix(runs: Sequence[RunData], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Steps and the seeds x evaluations matrix of one curve (on the evaluations all seeds share)."""
    n = min(len(r.steps) for r in runs)
    return runs[0].steps[:n], np.stack([r.metrics[key][:n] for r in runs])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"clean": "tab:blue", "perturbed": "tab:red"}


def plot_grid(
    study: Study, layout: Sequence[Sequence[str | None]], metric: str, title: str, out: Path,
    bands: dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> Path:  # fmt: skip
    """One panel per scenario: clean and perturbed group, mean over seeds and its 95 % band."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    rows, cols = len(layout), max(len(r) for r in layout)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.9 * rows), squeeze=False, sharex=True, sharey=True)
    for i, row in enumerate(layout):
        for j in range(cols):
            ax = axes[i][j]
            name = row[j] if j < len(row) else None
            if name is None:
                ax.set_axis_off()
                continue
            if name not in study.sums or not study.sums[name].has_curves:
                ax.text(0.5, 0.5, f"{name}: not run", ha="center", va="center", transform=ax.transAxes, color="gray")
                ax.set_title(name, fontsize=9)
                continue
            s = study.sums[name]
            steps, _ = _curve_matrix(s.runs, f"all_{metric}")
            for group, color in COLORS.items():
                mean, low, high = bands[(name, f"{group}_{metric}")]
                if not np.isfinite(mean).any():
                    continue  # base has no perturbed robots
                ax.plot(steps, mean, color=color)
                ax.fill_between(steps, low, high, color=color, alpha=0.2)
            ax.set_title(f"{name} ({s.n} seed{'s' if s.n != 1 else ''})", fontsize=9)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("environment steps")
    for row in axes:
        row[0].set_ylabel("success rate" if metric == "success" else "episode score")
    label = "robots: mean, 95 % bootstrap band over seeds"
    handles = [Line2D([], [], color=c, label=f"{g} {label}") for g, c in COLORS.items()]
    fig.legend(handles=handles, loc="upper right", fontsize=9)
    fig.suptitle(title)
    # fixed margins: tight_layout measured every label of the 15 panels and took most of the time
    fig.subplots_adjust(left=0.07, right=0.98, bottom=1.0 / (2.9 * rows), top=1 - 0.9 / (2.9 * rows), hspace=0.35)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


def _curve_bands(study: Study) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    curves = {}
    for name, s in study.sums.items():
        if not s.has_curves:
            continue
        for group in COLORS:
            for metric in ("score", "success"):
                key = f"{group}_{metric}"
                curves[(name, key)] = _curve_matrix(s.runs, key)[1]
    return stats.curve_bands(curves, reps=study.reps)


def plot_final(study: Study, out: Path) -> Path:
    """Each scenario's final success per group: mean (dot) and IQM (diamond) with their intervals."""
    plt = _pyplot()
    names = list(study.sums)
    height = 0.32 * len(names) + 1.6
    fig, axes = plt.subplots(1, 3, figsize=(13, height), sharey=True, squeeze=False)
    y = np.arange(len(names))[::-1]
    for ax, group in zip(axes[0], GROUPS):
        for k, (stat, marker, dy) in enumerate((("mean", "o", 0.15), ("iqm", "D", -0.15))):
            e = [study.est[(n, group, "success")][stat] for n in names]
            v = np.array([x.value for x in e])
            lo, hi = np.array([x.low for x in e]), np.array([x.high for x in e])
            ok = np.isfinite(v)
            err = np.nan_to_num(np.stack([v - lo, hi - v]), nan=0.0)[:, ok]
            ax.errorbar(v[ok], y[ok] + dy, xerr=err, fmt=marker, ms=4, capsize=2, color=f"C{k}", label=stat.upper())
        ax.axvline(SUCCESS_MIN, color="gray", ls=":", lw=1)
        ax.set(title=f"{group} robots", xlabel="final success", xlim=(-0.02, 1.02))
        ax.grid(alpha=0.3, axis="x")
    axes[0][0].set_yticks(y, [f"{n} ({study.sums[n].n})" for n in names], fontsize=8)
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Final success over seeds (seeds in brackets): mean and IQM, 95 % expanded bootstrap intervals")
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.7 / height, top=1 - 0.75 / height, wspace=0.08)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


PROFILE_PANELS = (
    ("IF", ("base", "IF5", "IF15", "IF25")),
    ("IV", ("base", "IV5", "IV15", "IV25")),
    ("OF", ("base", "OF5", "OF15", "OF25")),
    ("OV", ("base", "OV5", "OV15", "OV25")),
    ("Fig. 3", ("base",) + FIG3),
)


def plot_profiles(study: Study, out: Path) -> Path:
    """rliable performance profiles of final success: clean (top) and perturbed (bottom) robots."""
    plt = _pyplot()
    from rliable import plot_utils

    taus = np.linspace(0.0, 1.0, 101)
    others = [s for s in study.sums if s not in FIG2 + FIG3]
    panels = list(PROFILE_PANELS) + ([("other", ("base", *others))] if others else [])
    fig, axes = plt.subplots(2, len(panels), figsize=(3.6 * len(panels), 6.4), squeeze=False, sharey=True)
    for row, group in enumerate(("clean", "perturbed")):
        samples = {n: study.sums[n].success(group) for n in study.sums}
        # base has no perturbed robots: its clean group is the reference in both rows
        if "base" in study.sums:
            samples["base"] = study.sums["base"].success("clean")
        prof = stats.profiles(samples, taus, reps=study.reps)
        for col, (title, names) in enumerate(panels):
            ax = axes[row][col]
            shown = [n for n in names if n in prof]
            if shown:
                colors = {n: f"C{i}" for i, n in enumerate(shown)}
                plot_utils.plot_performance_profiles(
                    {n: prof[n][0] for n in shown}, taus, {n: prof[n][1] for n in shown}, ax=ax, colors=colors,
                    xlabel="final success (tau)" if row else "", ylabel="", labelsize="small", ticklabelsize="small",
                )  # fmt: skip
                ax.legend(fontsize=7, loc="lower left")
            ax.set_title(f"{title}: {group}", fontsize=9)
    for row, group in enumerate(("clean", "perturbed")):
        axes[row][0].set_ylabel(f"fraction of seeds, {group} robots,\nwith final success > tau", fontsize=8)
    fig.suptitle("Performance profiles (rliable) of final success, 95 % bands; base's clean robots in both rows")
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.09, top=0.9, wspace=0.08, hspace=0.3)
    replace_atomic(out, lambda tmp: fig.savefig(tmp, dpi=100))  # never a 0-byte figure on a full disk
    plt.close(fig)
    return out


def write_figures(study: Study, results: Path) -> list[Path]:
    paths = []
    if any(s.has_curves for s in study.sums.values()):
        bands = _curve_bands(study)
        fig2 = [["base", None, None]] + [[f"{k}{n}" for n in FIG2_COUNTS] for k in FIG2_ROWS]
        fig3 = [list(FIG3[:2]), list(FIG3[2:])]
        others = [s for s in study.sums if s not in FIG2 + FIG3]
        layouts = [("fig2", fig2, "Fig. 2 layout: base and 12 scenarios")]
        layouts.append(("fig3", fig3, "Fig. 3 layout: large and per-robot (multi) perturbations"))
        if others:
            layouts.append(("other", [others[i : i + 3] for i in range(0, len(others), 3)], "Other scenarios"))
        for stem, layout, title in layouts:
            for metric in ("score", "success"):
                out = results / f"{stem}_{metric}.png"
                paths.append(plot_grid(study, layout, metric, f"{title}: {metric}", out, bands))
    paths.append(plot_final(study, results / "final_success.png"))
    paths.append(plot_profiles(study, results / "profiles.png"))
    return paths


# -- the report -----------------------------------------------------------------------------


def _steps(n: float) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k" if n >= 1e4 else f"{n:,.0f}"


def _to_90(s: Summary) -> str:
    hit = [x for x in s.steps_to_90 if x is not None]
    if not hit:
        return "—"
    text = _steps(float(np.mean(hit)))
    return text if len(hit) == s.n else f"{text} ({len(hit)}/{s.n} seeds)"


def _setup(runs: Sequence[RunData], study: Study, evals: dict[str, dict]) -> list[str]:
    sums = study.sums
    complete = [r for r in runs if r.complete]
    lines = [
        f"- {len(complete)} complete runs in {len(sums)} scenario{'s' if len(sums) != 1 else ''} "
        f"({len(runs) - len(complete)} incomplete runs ignored{': ' if len(runs) > len(complete) else ''}"
        f"{', '.join(r.name for r in runs if not r.complete)})."
    ]
    if complete and not any(r.recorded for r in complete):
        lines.append(
            f"- **Read from `{EVALUATIONS}` alone**: this directory holds no run directories, so there are no "
            "learning curves (the stability and start parts are not tested, no curve figures) and no configs "
            "(runs named `<scenario>-s<seed>`, 30 robots assumed)."
        )
    seeds = sorted({tuple(s.seeds) for s in sums.values()})
    lines.append(
        "- Seeds per scenario: " + "; ".join(f"{len(x)} ({', '.join(map(str, x))})" for x in seeds)
        if seeds
        else "- Seeds: none"
    )
    fewest = min((s.n for s in sums.values()), default=0)
    if fewest < stats.MIN_SEEDS:
        lines.append(
            f"- **{fewest} seeds in some scenario: fewer than the {stats.MIN_SEEDS} any rule needs**, so the parts "
            "that read it are undecided whatever the numbers; its intervals are shown but are too narrow to trust."
        )
    telling = [r for r in complete if _set_matters(r.config)]
    sets = sorted({r.magnitudes for r in telling})
    recorded = any(r.recorded for r in complete)
    same = _order({r.config.scenario for r in complete} - {r.config.scenario for r in telling})
    lines.append(
        f"- Magnitude set: **{', '.join(sets) or '—'}** ("
        + ("`paper`: the paper's text; `code`: the released code's" if recorded else "not recorded: the paper's text")
        + (")" if len(sets) < 2 else "); **runs differ in their magnitude set: scenarios may not be comparable**")
        + (f"; the runs of {', '.join(same)} are the same in both sets" if same and telling else "")
        + "."
    )
    sources = {s.source for s in sums.values()}
    episodes = sorted({int(r["episodes_per_robot"]) for r in evals.values()})
    lines.append(
        "- Final success from: "
        + "; ".join(
            f"{src} ({', '.join(n for n, s in sums.items() if s.source == src)})"
            if len(sources) > 1
            else f"{src}, every scenario"
            for src in sorted(sources)
        )
        + (f". Re-evaluations: {', '.join(map(str, episodes))} episodes per robot." if evals else ".")
    )
    curved = [r for r in complete if r.has_curves]
    if curved:
        cfgs = [r.config for r in curved]
        budget = sorted({c.total_steps for c in cfgs})
        reached = sorted({int(r.steps[-1]) for r in curved})
        n_evals = sorted({len(r.steps) for r in curved})
        lines.append(
            f"- Steps per run: {', '.join(_steps(b) for b in budget)} asked "
            f"({', '.join(f'{x:,}' for x in reached)} env steps reached), {', '.join(map(str, n_evals))} evaluations "
            f"each, so the last 20 % is the last {', '.join(str(len(_last(np.zeros(n)))) for n in n_evals)}; "
            f"the paper trains 4M steps."
        )
        robots = sorted({c.robots for c in cfgs})
        lines.append(f"- Robots per run: {', '.join(map(str, robots))} (the paper: 30).")
        default = TrainConfig()
        varying = [f.name for f in dataclasses.fields(TrainConfig) if len({getattr(c, f.name) for c in cfgs}) > 1]
        changed = [
            f"{f.name}={getattr(cfgs[0], f.name)!r}"
            for f in dataclasses.fields(TrainConfig)
            if f.name not in ("scenario", "seed", "magnitude", "total_steps", "robots")
            and f.name not in varying
            and getattr(cfgs[0], f.name) != getattr(default, f.name)
        ]
        lines.append(f"- Settings changed from the defaults: {', '.join(changed) if changed else 'none'}.")
        mixed = [v for v in varying if v not in ("scenario", "seed", "magnitude")]
        if mixed:
            lines.append(f"- **Warning: runs differ in {', '.join(mixed)}**; scenarios may not be comparable.")
    lines.append(f"- Bootstrap: {study.reps:,} resamples per interval (rliable) and per difference (scipy).")
    return lines


def _converged_text(s: Summary) -> str:
    k = int(s.converged.sum())
    lo, hi = stats.wilson(k / s.n, s.n) if s.n else (math.nan, math.nan)
    return f"{k}/{s.n} [{lo:.2f}, {hi:.2f}]" if s.n else "—"


def _final_tables(study: Study) -> list[str]:
    out = [
        "### Final success",
        "",
        "Mean and interquartile mean (IQM) over seeds, each with its 95 % interval (expanded percentile "
        f"bootstrap, rliable). *Seeds >= {SUCCESS_MIN}*: the seeds that converge, with the Wilson interval of "
        "that fraction.",
        "",
        "| scenario | seeds | source | all: mean | all: IQM | clean: mean | clean: IQM | perturbed: mean "
        f"| perturbed: IQM | seeds >= {SUCCESS_MIN} |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in study.sums.items():
        cells = [study.est[(name, g, "success")][m].text() for g in GROUPS for m in ("mean", "iqm")]
        out.append(f"| {name} | {s.n} | {s.source} | {' | '.join(cells)} | {_converged_text(s)} |")
    out += [
        "",
        "### Final score",
        "",
        "Episode score (sum of rewards), mean and IQM over seeds with 95 % intervals.",
        "",
        "| scenario | seeds | all: mean | all: IQM | clean: mean | perturbed: mean |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in study.sums.items():
        e = {g: study.est[(name, g, "score")] for g in GROUPS}
        out.append(
            f"| {name} | {s.n} | {e['all']['mean'].text('.0f')} | {e['all']['iqm'].text('.0f')} "
            f"| {e['clean']['mean'].text('.0f')} | {e['perturbed']['mean'].text('.0f')} |"
        )
    return out


def _diff_cell(d: stats.Difference, na: int, nb: int) -> str:
    if not math.isfinite(d.value):
        return "—"
    if not d.decides:
        return f"{d.text()}: too few seeds ({min(na, nb)} < {stats.MIN_SEEDS})"
    if d.sign:
        return f"{d.text()}: **{'higher' if d.sign > 0 else 'lower'}**"
    return f"{d.text()}: {NO_DIFFERENCE} ({na} vs {nb} seeds)"


def _against_base(study: Study) -> list[str]:
    if "base" not in study.sums or len(study.sums) < 2:
        return []
    base = study.sums["base"]
    ref = base.success("clean")
    out = [
        "### Against base",
        "",
        "Difference of mean final success, scenario - base, with its 95 % interval (stratified two-sample "
        "bootstrap, expanded): *lower* / *higher* only when the interval excludes 0. The clean and perturbed "
        "groups are compared with base's robots (all clean).",
        "",
        "| scenario | all - base | clean - base | perturbed - base |",
        "| --- | --- | --- | --- |",
    ]
    for name, s in study.sums.items():
        if name == "base":
            continue
        cells = [_diff_cell(study.compare([s.success(g)], [ref]), s.n, base.n) for g in GROUPS]
        out.append(f"| {name} | {' | '.join(cells)} |")
    return out


def _curves_table(study: Study) -> list[str]:
    curved = {n: s for n, s in study.sums.items() if s.has_curves}
    if not curved:
        return []
    est = stats.estimates({n: s.instability for n, s in curved.items()}, reps=study.reps)
    out = [
        "### Learning curves",
        "",
        "Training evaluations (few episodes each). Steps to 90 %: first evaluation with `all_success` >= 0.9 "
        "(mean over the seeds that got there). Instability and start as defined in the rule; instability "
        "with its 95 % interval.",
        "",
        "| scenario | seeds | steps to 90 % | instability (last-20 % success std) | start (first-20 % success) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for n, s in curved.items():
        out.append(
            f"| {n} | {s.n} | {_to_90(s)} | {est[n]['mean'].text('.3f')} | {np.mean(s.start):.2f} "
            f"(min {np.min(s.start):.2f}) |"
        )
    return out


def _runs_table(study: Study) -> list[str]:
    out = [
        "## Every run",
        "",
        "Each run's final success per group with its 95 % Wilson interval over the episodes it was measured on.",
        "",
        "| run | source | episodes (all / clean / perturbed) | all | clean | perturbed |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for s in study.sums.values():
        for r, f in zip(s.runs, s.finals):
            cells = []
            for g in GROUPS:
                p, k = f.success[g], f.episodes[g]
                lo, hi = stats.wilson(p, k)
                cells.append("—" if not k or not math.isfinite(p) else f"{p:.3f} [{lo:.3f}, {hi:.3f}]")
            eps = " / ".join(str(f.episodes[g]) for g in GROUPS)
            out.append(f"| {r.name} | {f.source} | {eps} | {' | '.join(cells)} |")
    return out


def render(results: Path, reps: int = stats.REPS, figures: bool = True) -> str:
    """The text of REPORT.md (figures are written alongside unless `figures` is False)."""
    runs = load_runs(results)
    if not runs:
        runs = runs_from_evaluations(results)
    evals = load_evaluations(results, runs)
    stale = [r.name for r in runs if r.complete and r.recorded and r.name not in evals] if evals else []
    study = Study.of(summarize(runs, evals), reps=reps)
    pngs = write_figures(study, results) if figures else []
    claims = evaluate_claims(study)
    out = [f"# Study report: {results.name}", "", "## Setup", "", *_setup(runs, study, evals), ""]
    out += ["## Verdict rule", "", VERDICT_RULE, "## Claims", ""]
    out += ["| claim | the paper says | our evidence | verdict |", "| --- | --- | --- | --- |"]
    for c in claims:
        evidence = "<br>".join(f"*{p.outcome}*: {p.evidence}" for p in c.parts)
        out.append(f"| {c.id} | {c.statement} | {evidence} | **{c.verdict}** |")
    verdicts = (REPRODUCED, PARTLY, NOT_REPRODUCED, UNDECIDED, NOT_TESTED)
    counts = {v: sum(c.verdict == v for c in claims) for v in verdicts}
    out += ["", "Summary: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", ""]
    out += ["## Per-scenario results", "", *_final_tables(study), ""]
    out += [*_against_base(study), ""] if "base" in study.sums and len(study.sums) > 1 else []
    out += [*_curves_table(study), ""] if any(s.has_curves for s in study.sums.values()) else []
    if stale:
        out += [f"Not re-evaluated at their final step (training evaluations used): {', '.join(stale)}.", ""]
    out += [*_runs_table(study), "", "## Figures", ""]
    for p in pngs:
        out += [f"![{p.stem}]({p.name})", ""]
    kept = sorted(p.name for p in results.glob("*.png") if p not in pngs)
    if figures and kept:
        out += [f"Not drawn by this report (left from an earlier one, possibly of other rules): {', '.join(kept)}.", ""]
    return "\n".join(out)


def write_report(results: Path, reps: int = stats.REPS, figures: bool = True) -> Path:
    text = render(results, reps, figures)
    path = results / "REPORT.md"
    write_atomic(path, text + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """sweeps.report; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("sweeps.report", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="sweeps.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path, help="a sweep's results directory (sweeps.run --out)")
    p.add_argument(
        "--reps", type=int, default=stats.REPS, help=f"bootstrap resamples per interval (default {stats.REPS})"
    )
    args = p.parse_args(argv)
    if not args.results.is_dir():
        p.error(f"{args.results} is not a directory")
    if not 100 <= args.reps <= 1_000_000:
        p.error(f"--reps must be in [100, 1000000], got {args.reps}")
    try:
        runs = load_runs(args.results) or runs_from_evaluations(args.results)
        if not any(r.complete for r in runs):
            p.error(
                f"{args.results} holds no complete run (a directory with config.json, metrics.csv, final.json) "
                f"and no {EVALUATIONS} of runs named <scenario>-s<seed>"
            )
        path = write_report(args.results, args.reps)
    except ReportError as e:
        p.error(str(e))
    except OSError as e:  # a full disk: the file named, the earlier report's files intact
        p.error(f"cannot write {e.filename or args.results} ({e.strerror or e})")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
