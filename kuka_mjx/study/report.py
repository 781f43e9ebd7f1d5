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
import sys
from collections.abc import Sequence
from pathlib import Path

from kuka_mjx import cli, stop
from kuka_mjx.runs.rundir import write_atomic
from kuka_mjx.study import claims, stats, tables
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
from kuka_mjx.study.figures import write_figures
from kuka_mjx.study.files import SWEEP_REPORT
from kuka_mjx.study.results import (  # re-exported: callers read a sweep's results through the report
    EVALUATIONS,
    INITIAL,
    ReportError,
    Study,
    Summary,
    load_evaluations,
    load_runs,
    runs_from_evaluations,
    summarize,
)

__all__ = [  # the report's API, and what it re-exports of the claims' words and of results.py
    "CONTRADICTED", "CONVERGE_FRACTION", "EVALUATIONS", "HOLDS", "INITIAL", "NO_DIFFERENCE", "NOT_REPRODUCED",
    "NOT_TESTED", "PARTLY", "REPRODUCED", "STABILITY_MARGIN", "UNDECIDED", "ReportError", "Study", "Summary",
    "evaluate_claims", "load_evaluations", "load_runs", "main", "render", "runs_from_evaluations", "summarize",
    "verdict_rule", "write_report",
]  # fmt: skip

CONVERGE_FRACTION, STABILITY_MARGIN = claims.CONVERGE_FRACTION, claims.STABILITY_MARGIN  # for callers of report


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
  shown at {" / ".join(map(str, SENSITIVITY))}) **and** its training curve (all robots: a group's 10-50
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
  unannealed runs (`--set anneal_learning_rate=false`) evaluated on several hundred episodes over the late window. These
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


Part, ClaimResult = claims.Part, claims.ClaimResult


def evaluate_claims(
    study: Study | dict[str, Summary], entries: Sequence[claims.Claim] | None = None, level: float = SUCCESS_MIN
) -> list[ClaimResult]:
    """The claims (the paper's and any registered; or `entries`), Holm-corrected over their parts."""
    if not isinstance(study, Study):
        study = Study.of(study)
    return claims.evaluate(study, entries, level)


# -- the report -----------------------------------------------------------------------------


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
    out = [f"# Study report: {results.name}", "", "## Setup", "", *tables.setup(runs, study, evals), ""]
    out += ["## Verdict rule", "", verdict_rule(entries), "## Claims", ""]
    out += [*tables.claims_table(found), "", *tables.sensitivity_table(by_level), ""]
    out += ["## Per-scenario results", "", *tables.final_tables(study), ""]
    out += [*tables.against_base(study), ""] if "base" in study.sums and len(study.sums) > 1 else []
    out += [*tables.curves_table(study), ""] if any(s.has_curves for s in study.sums.values()) else []
    if stale:
        out += [f"Not re-evaluated at their final step (training evaluations used): {', '.join(stale)}.", ""]
    out += [*tables.runs_table(study), "", "## Figures", ""]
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
    path = results / SWEEP_REPORT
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
