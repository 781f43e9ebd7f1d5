"""Turn a sweep's results into REPORT.md: intervals over seeds, comparisons, the paper's claims, figures.

    python -m sweeps.report RESULTS_DIR [--reps N] [--claims FILE]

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
written into the report before any number (verdict_rule(), generated from the claims' entries
in study/claims.py) with its uncertainty inside it: a part holds, is contradicted, or is
undecided at this sample size; verdicts are shown after Benjamini-Hochberg and Holm correction
over the claims table and uncorrected, and at the convergence levels 0.7 / 0.8 / 0.9.
`--claims FILE` adds a user's claims (a JSON list of entries, see study/claims.py);
`claims.register` does the same from Python. Statistics: study/stats.py.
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
from kuka_mjx.study import claims, stats
from kuka_mjx.study.claims import (  # the verdict rule's constants and words live with the claims
    CONTRADICTED,
    HOLDS,
    LAST_FRACTION,
    NO_DIFFERENCE,
    NOT_REPRODUCED,
    NOT_TESTED,
    PARTLY,
    PLATEAU_RISE,
    REPRODUCED,
    SENSITIVITY,
    SUCCESS_MIN,
    UNDECIDED,
)  # fmt: skip

CONVERGE_FRACTION, STABILITY_MARGIN = claims.CONVERGE_FRACTION, claims.STABILITY_MARGIN  # for callers of report

GROUPS = ("all", "clean", "perturbed")

# -- the verdict rule: constants, then the words that go into the report --------------------

_RULE_HEAD = f"""\
Fixed before the numbers below and applied by `kuka_mjx/study/claims.py` (each claim a declarative
entry: its parts, each one rule on named scenarios); the statistics are `kuka_mjx/study/stats.py`'s.

**Measurements, one value per seed.**
- *Final success*: the fraction of successful episodes of the final policy, over all robots (`all`)
  or one group (`clean`, `perturbed`). Read from the re-evaluation in `evaluations.json` when every
  seed of the scenario has one at its final step (600 episodes at `--episodes 20`), else from the
  run's last training evaluation; the *source* column says which.
- *A seed converges* when its final success is >= the level ({SUCCESS_MIN}; every verdict is also
  shown at {' / '.join(map(str, SENSITIVITY))}) **and** its training curve (all robots: a group's 10-50
  episodes per evaluation are too few to date a plateau) has plateaued: the mean of the last
  {LAST_FRACTION:.0%} of the training evaluations exceeds the mean of the {LAST_FRACTION:.0%} before by less than
  {PLATEAU_RISE} (about twice the standard error of that difference under the binomial noise of 60-episode
  evaluations at success 0.8). Without curves the level alone decides.
- *Instability*: over the last {LAST_FRACTION:.0%} of the training evaluations (the last ceil({LAST_FRACTION} n), at
  least 2), the std of the group's success **above its noise floor**: the signed root of var(x) - mean(x (1 - x)
  / (m - 1)), the sample variance less the binomial variance of an evaluation of m episodes (m = 60 for
  `all` at 2 episodes x 30 robots). The raw std and the floor are in the learning-curve table. The training
  runs anneal the learning rate towards 0 over their last updates, which suppresses late instability by
  construction, and m = 60 episodes leave a floor of ~0.05 at success 0.8: a stability claim would need
  unannealed runs (`--preset unannealed`) evaluated on several hundred episodes over the late window. These
  data are not that; the stability parts are tested on what there is and say so.
- *Initial condition*: a seed's first training evaluation (after the first eval_every steps: the recorded
  state nearest the initial policy; no evaluation at step 0 is recorded). A seed *starts at a
  disadvantage* when it is in the lower half of its scenario's seeds by it.

**Intervals, one method per kind of quantity** (each table names its own):
- a mean over seeds: {stats.MEAN.caption()};
- a difference of means: {stats.PAIRED.caption()}, where both arms hold the same seeds (seed k starts from
  the same networks in every scenario), else {stats.DIFF.caption()};
  pooled comparisons weigh each scenario equally and resample each pair of scenarios apart; a trend is
  the same bootstrap of a contrast of the scenario means;
- a success rate over episodes, or a fraction of seeds: {stats.RATE.caption()}.
The p-value of a bootstrap interval is the nominal level at which it reaches the null (p < 0.05 exactly
when the 95 % interval excludes it); a Wilson interval's is the score test's.
**No rule decides with fewer than {stats.MIN_SEEDS} seeds in a scenario it reads** (at 3 seeds no bootstrap or
permutation test can hold 5 %): such a part is *{UNDECIDED}*.

**Multiplicity.** The claims table's tested parts are one family. The *verdict* uses outcomes corrected by
Benjamini-Hochberg (false-discovery rate <= 5 % over the family: a part stays decided when its adjusted
p-value is < 0.05); beside it the verdict under Holm's step-down method (family-wise error <= 5 %, the
stricter reading) and the *uncorrected* one (each part at 5 % on its own). With ~45 parts Holm asks the
smallest p-value to be below 0.05 / 45 = 0.0011, which a count of 10 seeds cannot reach (10 of 10
converging: score-test p 0.0016): under Holm a 10-seed study decides no convergence part. The
against-base table is a second family, corrected the same two ways.

**Parts.** Each part *{HOLDS}*, is *{CONTRADICTED}*, is *{UNDECIDED}* (the interval does not decide, too
few seeds, or decided only before correction) or is *{NOT_TESTED}* (a scenario, or the learning curves,
missing). The rules the claims below use:
"""

_RULE_TAIL = f"""
**Claims.** *{REPRODUCED}*: every part holds. *{PARTLY}*: some hold, or all tested parts hold but some
were not tested. *{NOT_REPRODUCED}*: none holds and at least one is contradicted. *{UNDECIDED}*: none holds
and none is contradicted. *{NOT_TESTED}*: no part could be tested.
"""


def verdict_rule(entries: Sequence[claims.Claim] | None = None) -> str:
    """The verdict rule's text, its part rules generated from the claims' entries."""
    entries = claims.registered() if entries is None else entries
    return _RULE_HEAD + claims.rule_text(entries) + "\n" + _RULE_TAIL


VERDICT_RULE = verdict_rule(claims.CLAIMS)

FIG2_ROWS = ("IF", "IV", "OF", "OV")
FIG2_COUNTS = (5, 15, 25)
FIG2 = ("base",) + tuple(f"{k}{n}" for k in FIG2_ROWS for n in FIG2_COUNTS)
FIG3 = ("IF15-large", "OF15-large", "OF25-multi", "IF25-multi")  # the paper's panel order (a)-(d)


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
    initial: dict | None = None  # its step-0 networks' evaluation (initial.json), where there is one

    @property
    def steps(self) -> np.ndarray:
        return self.metrics.get("env_steps", np.array([]))

    @property
    def has_curves(self) -> bool:
        return len(self.steps) > 0


class ReportError(Exception):
    """A results directory whose files cannot be read as asked."""


EVALUATIONS = "evaluations.json"  # kuka_mjx.evaluate --json output, optional
INITIAL = claims.INITIAL_FILE  # kuka_mjx.evaluate --initial --json output, optional (claim C11)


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
    """Every run directory under `results` (any directory with config.json and metrics.csv), each
    with its step-0 evaluation where `results`/initial.json has one."""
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
    attach_initial(results, runs)
    return runs


def _read_evaluations(results: Path, name: str = EVALUATIONS) -> list[dict]:
    path = results / name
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


def attach_initial(results: Path, runs: Sequence[RunData]) -> None:
    """Give each run its step-0 evaluation from initial.json (rows of `kuka_mjx.evaluate --initial`)."""
    rows = {Path(r["run"]).name: r for r in _read_evaluations(results, INITIAL)}
    for name, row in rows.items():
        if int(row["env_steps"]) != 0:
            raise ReportError(f"{results / INITIAL}: row {name} is at {int(row['env_steps']):,} steps, not 0 "
                              "(written by kuka_mjx.evaluate without --initial?)")  # fmt: skip
    for r in runs:
        r.initial = rows.get(r.name)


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


Part, ClaimResult = claims.Part, claims.ClaimResult


def evaluate_claims(
    study: Study | dict[str, Summary], entries: Sequence[claims.Claim] | None = None, level: float = SUCCESS_MIN
) -> list[ClaimResult]:
    """The claims (the paper's and any registered; or `entries`), Holm-corrected over their parts."""
    if not isinstance(study, Study):
        study = Study.of(study)
    return claims.evaluate(study, entries, level)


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
        f"Mean and interquartile mean (IQM) over seeds; intervals: {stats.MEAN.caption()}. *Seeds >= "
        f"{SUCCESS_MIN}*: the seeds whose final success (all robots) reaches {SUCCESS_MIN}, with the "
        f"{stats.RATE.caption()} of that fraction (the level alone; the claims add the plateau).",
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
        f"Episode score (sum of rewards), mean and IQM over seeds; intervals: {stats.MEAN.caption()}.",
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


def _diff_cell(d: stats.Difference, na: int, nb: int, p_bh: float, p_holm: float) -> str:
    if not math.isfinite(d.value):
        return "—"
    if not d.decides:
        return f"{d.text()}: too few seeds ({min(na, nb)} < {stats.MIN_SEEDS})"
    word = "higher" if d.sign > 0 else "lower"
    ps = f"p {d.p:.3f}, BH {p_bh:.3f}, Holm {p_holm:.3f}"
    if d.sign and p_holm < stats.ALPHA:
        return f"{d.text()}: **{word}** ({ps})"
    if d.sign and p_bh < stats.ALPHA:
        return f"{d.text()}: **{word}**, not under Holm ({ps})"
    if d.sign:
        return f"{d.text()}: {word} uncorrected only ({ps})"
    return f"{d.text()}: {NO_DIFFERENCE} ({na} vs {nb} seeds; p {d.p:.3f})"


def _against_base(study: Study) -> list[str]:
    if "base" not in study.sums or len(study.sums) < 2:
        return []
    base = study.sums["base"]
    ref = base.success("clean")
    rows = []
    for name, s in study.sums.items():
        if name == "base":
            continue
        paired = s.seeds == base.seeds
        diffs = [
            stats.compare_paired([s.success(g)], [ref], study.reps) if paired else study.compare([s.success(g)], [ref])
            for g in GROUPS
        ]
        rows.append((name, s, diffs))
    ps = [d.p for _, _, ds in rows for d in ds]
    adjusted = iter(zip(stats.bh(ps), stats.holm(ps)))
    methods = sorted({d.method.caption() for _, _, ds in rows for d in ds})
    out = [
        "### Against base",
        "",
        "Difference of mean final success, scenario - base. Intervals: "
        + "; ".join(methods)
        + ". *lower* / *higher* in bold when the interval excludes 0 and the difference stays decided after "
        "Benjamini-Hochberg over this table's cells (false-discovery rate 5 %; *not under Holm* where the "
        "family-wise correction undoes it); *uncorrected only* where it excludes 0 at 5 % alone. The clean and "
        "perturbed groups are compared with base's robots (all clean).",
        "",
        "| scenario | all - base | clean - base | perturbed - base |",
        "| --- | --- | --- | --- |",
    ]
    for name, s, diffs in rows:
        cells = [_diff_cell(d, s.n, base.n, *next(adjusted)) for d in diffs]
        out.append(f"| {name} | {' | '.join(cells)} |")
    return out


def _curves_table(study: Study) -> list[str]:
    curved = {n: s for n, s in study.sums.items() if s.has_curves}
    if not curved:
        return []
    parts = {n: claims.instability(s) for n, s in curved.items()}
    est = stats.estimates({(n, k): v[k] for n, v in parts.items() for k in ("raw", "excess")}, reps=study.reps)
    episodes = sorted({claims.episodes_per_eval(s) for s in curved.values()})
    out = [
        "### Learning curves",
        "",
        f"Training evaluations ({', '.join(map(str, episodes))} episodes each over all robots). Steps to 90 %: "
        "first evaluation with `all_success` >= 0.9 (mean over the seeds that got there). Instability over the "
        f"last {LAST_FRACTION:.0%} of the evaluations: the raw std; the *noise floor*, the std that the binomial "
        "noise of an evaluation's episodes alone gives (mean over seeds); the share of the raw variance that "
        "floor explains; and the instability *above the floor* that the claims test. First evaluation: mean "
        "(and min) success at the first training evaluation; initial score: mean (min to max) score of the "
        f"step-0 policies from {INITIAL}, the measure claim C11 ranks seeds by. Intervals: {stats.MEAN.caption()}.",
        "",
        "| scenario | seeds | steps to 90 % | raw std | noise floor | floor / raw variance | above the floor "
        "| first evaluation | initial score | plateaued seeds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for n, s in curved.items():
        raw, floor = parts[n]["raw"], parts[n]["floor"]
        # np.std (ddof 0) against the floor: the share of the observed spread that is evaluation noise
        k = claims.window(len(s.runs[0].steps))
        share = float(np.mean(floor**2)) / max(float(np.mean(raw**2)) * k / (k - 1), 1e-12)
        first = claims.first_eval(s)
        initial = claims.initial_eval(s)
        init_text = "—"
        if initial is not None:
            init_text = f"{np.mean(initial):.0f} ({np.min(initial):.0f} to {np.max(initial):.0f})"
        flat = claims.plateaued(s)
        out.append(
            f"| {n} | {s.n} | {_to_90(s)} | {est[(n, 'raw')]['mean'].text('.3f')} | {np.mean(floor):.3f} "
            f"| {share:.0%} | {est[(n, 'excess')]['mean'].text('.3f')} | {np.mean(first):.2f} "
            f"(min {np.min(first):.2f}) | {init_text} | {int(flat.sum())}/{s.n} |"
        )
    return out


def _claims_table(results: Sequence[ClaimResult]) -> list[str]:
    out = [
        "| claim | the paper says | tested as (parts) | our evidence (uncorrected -> BH) | verdict (BH) "
        "| Holm | uncorrected |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in results:
        tested = "<br>".join(s.describe() for s in c.specs)
        evidence = "<br>".join(
            f"*{p.outcome}*"
            + (f" -> *{p.corrected}*" if p.corrected and p.corrected != p.outcome else "")
            + (f" (p {p.p:.4f}, BH {p.p_bh:.3f}, Holm {p.p_holm:.3f})" if math.isfinite(p.p_holm) else "")
            + f": {p.evidence}"
            for p in c.parts
        )
        out.append(
            f"| {c.id} | {c.statement} | {tested} | {evidence} | **{c.verdict}** | {c.holm} | {c.uncorrected} |"
        )
    out += [
        "",
        f"Intervals: differences, {stats.PAIRED.caption()} (*paired*: the same seeds in both arms) or "
        f"{stats.DIFF.caption()} (*two-sample*); means, {stats.MEAN.caption()}; fractions of seeds, "
        f"{stats.RATE.caption()}. p: each part's own test; BH, Holm: adjusted over the table's "
        f"{sum(p.tested for c in results for p in c.parts)} tested parts.",
    ]
    verdicts = (REPRODUCED, PARTLY, NOT_REPRODUCED, UNDECIDED, NOT_TESTED)
    getters: tuple[tuple[str, Callable[[ClaimResult], str]], ...] = (
        ("Summary (BH)", lambda c: c.verdict), ("Holm", lambda c: c.holm), ("Uncorrected", lambda c: c.uncorrected),
    )  # fmt: skip
    for label, get in getters:
        counts = {v: sum(get(c) == v for c in results) for v in verdicts}
        out += ["", f"{label}: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + "."]
    return out


def _sensitivity_table(by_level: dict[float, list[ClaimResult]]) -> list[str]:
    levels = list(by_level)
    out = [
        "### Sensitivity to the convergence level",
        "",
        "Each claim's verdict (BH; Holm / uncorrected in brackets) with a seed counted as converging at final success "
        f">= {' / '.join(map(str, levels))} (and a plateau). Claims whose parts do not count converging seeds "
        "cannot change.",
        "",
        "| claim | " + " | ".join(f"level {x}" for x in levels) + " |",
        "| --- |" + " --- |" * len(levels),
    ]
    for i, c in enumerate(by_level[levels[0]]):
        cells = [f"{r.verdict} ({r.holm} / {r.uncorrected})" for r in (by_level[x][i] for x in levels)]
        mark = "" if len(set(cells)) == 1 else " (changes)"
        out.append(f"| {c.id}{mark} | " + " | ".join(cells) + " |")
    return out


def _runs_table(study: Study) -> list[str]:
    out = [
        "## Every run",
        "",
        f"Each run's final success per group with its {stats.RATE.caption()} over the episodes it was measured on.",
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


def _figure_caption(stem: str) -> str:
    """The interval method under each figure, as under each table."""
    if stem == "final_success":
        return f"{stem}: each scenario's mean and IQM over seeds, per group; intervals: {stats.MEAN.caption()}."
    if stem == "profiles":
        return f"{stem}: rliable performance profiles of final success; bands: {stats.MEAN.caption()}."
    return f"{stem}: each group's mean over seeds at every training evaluation; bands: {stats.MEAN.caption()}."


def render(
    results: Path, reps: int = stats.REPS, figures: bool = True, entries: Sequence[claims.Claim] | None = None
) -> str:
    """The text of REPORT.md (figures are written alongside unless `figures` is False); the claims are
    the paper's and any registered (claims.register), or `entries`."""
    runs = load_runs(results)
    if not runs:
        runs = runs_from_evaluations(results)
    evals = load_evaluations(results, runs)
    stale = [r.name for r in runs if r.complete and r.recorded and r.name not in evals] if evals else []
    study = Study.of(summarize(runs, evals), reps=reps)
    pngs = write_figures(study, results) if figures else []
    entries = claims.registered() if entries is None else list(entries)
    by_level = {x: evaluate_claims(study, entries, x) for x in SENSITIVITY}
    found = by_level[SUCCESS_MIN]
    out = [f"# Study report: {results.name}", "", "## Setup", "", *_setup(runs, study, evals), ""]
    out += ["## Verdict rule", "", verdict_rule(entries), "## Claims", ""]
    out += [*_claims_table(found), "", *_sensitivity_table(by_level), ""]
    out += ["## Per-scenario results", "", *_final_tables(study), ""]
    out += [*_against_base(study), ""] if "base" in study.sums and len(study.sums) > 1 else []
    out += [*_curves_table(study), ""] if any(s.has_curves for s in study.sums.values()) else []
    if stale:
        out += [f"Not re-evaluated at their final step (training evaluations used): {', '.join(stale)}.", ""]
    out += [*_runs_table(study), "", "## Figures", ""]
    for p in pngs:
        out += [f"![{p.stem}]({p.name})", "", f"*{_figure_caption(p.stem)}*", ""]
    kept = sorted(p.name for p in results.glob("*.png") if p not in pngs)
    if figures and kept:
        out += [f"Not drawn by this report (left from an earlier one, possibly of other rules): {', '.join(kept)}.", ""]
    return "\n".join(out)


def write_report(
    results: Path, reps: int = stats.REPS, figures: bool = True, entries: Sequence[claims.Claim] | None = None
) -> Path:
    text = render(results, reps, figures, entries)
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
    p.add_argument(
        "--claims", type=Path, metavar="FILE",
        help="a JSON list of extra claims, each {id, statement, parts: [{rule, a, b, group}]} (study/claims.py)",
    )  # fmt: skip
    args = p.parse_args(argv)
    entries = None
    if args.claims is not None:
        try:
            entries = [*claims.registered(), *claims.load_claims(args.claims)]
        except ValueError as e:
            p.error(str(e).replace("\n", " "))
        if len({c.id for c in entries}) < len(entries):
            p.error(f"{args.claims}: a claim id repeats one of the paper's or another of the file's")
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
        path = write_report(args.results, args.reps, entries=entries)
    except ReportError as e:
        p.error(str(e))
    except OSError as e:  # a full disk: the file named, the earlier report's files intact
        p.error(f"cannot write {e.filename or args.results} ({e.strerror or e})")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
