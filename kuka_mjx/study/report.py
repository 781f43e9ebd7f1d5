"""Turn a sweep's results into REPORT.md: the paper's figures, a table per scenario, the claims.

    python -m sweeps.report RESULTS_DIR

Reads every complete run directory (config.json, metrics.csv, final.json) under RESULTS_DIR
and writes there REPORT.md, fig2_score.png / fig2_success.png (base + IF/IV/OF/OV x 5/15/25,
laid out like the paper's Fig. 2), fig3_score.png / fig3_success.png (the four extra cases
of Fig. 3) and, when other scenarios were run, other_score.png / other_success.png.
If RESULTS_DIR/evaluations.json holds re-evaluations of the final policies on many more
episodes (`python -m kuka_mjx.evaluate RESULTS_DIR/*/ --json RESULTS_DIR/evaluations.json`),
the report adds their table; the verdicts still read only the training evaluations.

Every claim of the paper's "Simulation Results" is checked by one fixed rule (VERDICT_RULE,
written into the report before any number) applied in code: a claim is split into parts,
each part scores in [0, 1], and the mean decides the verdict. Scenarios that were not run
make their parts "not tested", never failed.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import cli
from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig

# -- the verdict rule: constants, then the words that go into the report --------------------

SUCCESS_MIN = 0.8  # a seed converges: final all_success >= this ...
STABLE_STD_MAX = 0.1  # ... and the std of all_success over the last 20 % of evaluations <= this
LAST_FRACTION = 0.2  # "last 20 % of training": the last ceil(0.2 n) evaluations, at least 2
LESS_STABLE_FACTOR = 1.1  # A is less stable than B if its last-20 % score std is 10 % larger (see rule)
WORSE_MARGIN = 0.02  # A is worse than B if its mean success over training is lower by more than this
REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTED = "reproduced", "partly", "not reproduced", "not tested"

VERDICT_RULE = f"""\
Applied mechanically by `sweeps/report.py`, fixed before looking at the numbers below.

- **A seed converges** if its final evaluation has `all_success` >= {SUCCESS_MIN} (all robots,
  clean and perturbed) **and** the std of `all_success` over the last {LAST_FRACTION:.0%} of its
  evaluations (the last ceil({LAST_FRACTION} n), at least 2) is <= {STABLE_STD_MAX}.
- **"S converges"** scores the fraction of S's seeds that converge; **"S does not converge"**
  scores the fraction that do not.
- **"A converges less stably than B"** scores 1 if fewer of A's seeds converge than B's, or if
  as many converge and A's last-{LAST_FRACTION:.0%} std of `all_score` (mean over seeds) exceeds
  B's by a factor > {LESS_STABLE_FACTOR}; else 0.
- **"A hurts more than B"** scores 1 if A's success over training (mean `all_success` over all
  evaluations, mean over seeds) is lower than B's by more than {WORSE_MARGIN}, or, when the two
  are within {WORSE_MARGIN}, if A's mean `all_score` over all evaluations is lower; else 0.
- **Verdict of a claim** from the mean score of its tested parts: 1 -> *{REPRODUCED}*, >= 0.5 ->
  *{PARTLY}*, < 0.5 -> *{NOT_REPRODUCED}*. Parts whose scenarios were not run are *{NOT_TESTED}*;
  a claim with untested parts is at best *{PARTLY}*, one with no tested part is *{NOT_TESTED}*.
"""

FIG2_ROWS = ("IF", "IV", "OF", "OV")
FIG2_COUNTS = (5, 15, 25)
FIG2 = ("base",) + tuple(f"{k}{n}" for k in FIG2_ROWS for n in FIG2_COUNTS)
FIG3 = ("IF15-large", "OF15-large", "OF25-multi", "IF25-multi")  # the paper's panel order (a)-(d)


# -- loading --------------------------------------------------------------------------------


@dataclasses.dataclass
class RunData:
    """One run's config and learning curves (one entry per evaluation)."""

    name: str
    config: TrainConfig
    complete: bool
    metrics: dict[str, np.ndarray]

    @property
    def steps(self) -> np.ndarray:
        return self.metrics["env_steps"]


def load_runs(results: Path) -> list[RunData]:
    """Every run directory under `results` (any directory with config.json and metrics.csv)."""
    runs = []
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        if not ((d / "config.json").is_file() and (d / "metrics.csv").is_file()):
            continue
        with open(d / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        metrics = {k: np.array([float(r[k]) for r in rows]) for k in run_io.METRIC_FIELDS}
        runs.append(RunData(d.name, run_io.config_from_json(d), run_io.is_complete(d), metrics))
    return runs


class ReportError(Exception):
    """A results directory whose files cannot be read as asked."""


EVALUATIONS = "evaluations.json"  # kuka_mjx.evaluate --json output, optional


def load_evaluations(results: Path, runs: Sequence[RunData]) -> dict[str, dict]:
    """`kuka_mjx.evaluate` rows by run name, for the runs whose final checkpoint they evaluated.

    A row of another step count (the run was resumed or retrained since) is left out.
    """
    path = results / EVALUATIONS
    if not path.is_file():
        return {}
    try:
        rows = json.loads(path.read_text())
        by_name = {Path(r["run"]).name: r for r in rows}
        final = {r.name: int(r.steps[-1]) for r in runs if r.complete}
        return {n: r for n, r in by_name.items() if final.get(n) == int(r["env_steps"])}
    except (ValueError, TypeError, KeyError) as e:
        raise ReportError(f"{path} is not kuka_mjx.evaluate --json output ({type(e).__name__}: {e})") from e


# -- per-scenario summary -------------------------------------------------------------------


def _last(x: np.ndarray) -> np.ndarray:
    n = len(x)
    k = min(n, max(2, math.ceil(LAST_FRACTION * n)))
    return x[-k:]


@dataclasses.dataclass
class Summary:
    """One scenario over its complete seeds; every per-seed array is indexed like `seeds`."""

    scenario: str
    seeds: list[int]
    runs: list[RunData]
    final_success: np.ndarray
    final_score: np.ndarray
    final_clean_success: np.ndarray
    final_perturbed_success: np.ndarray
    steps_to_90: list[int | None]
    last_score_std: np.ndarray
    last_success_std: np.ndarray
    success_over_training: np.ndarray
    score_over_training: np.ndarray

    @property
    def converged(self) -> np.ndarray:
        return (self.final_success >= SUCCESS_MIN) & (self.last_success_std <= STABLE_STD_MAX)

    @property
    def converged_fraction(self) -> float:
        return float(self.converged.mean())

    @property
    def n(self) -> int:
        return len(self.seeds)


def summarize(runs: Sequence[RunData]) -> dict[str, Summary]:
    """Complete runs grouped by scenario (paper order first, then the rest by name)."""
    by_scenario: dict[str, list[RunData]] = {}
    for r in runs:
        if r.complete and len(r.steps):
            by_scenario.setdefault(r.config.scenario, []).append(r)
    order = [s for s in FIG2 + FIG3 if s in by_scenario] + sorted(s for s in by_scenario if s not in FIG2 + FIG3)
    out = {}
    for s in order:
        rs = sorted(by_scenario[s], key=lambda r: r.config.seed)

        def m(key: str, f: Callable[[np.ndarray], float], rs: list[RunData] = rs) -> np.ndarray:
            return np.array([f(r.metrics[key]) for r in rs])

        reached = []
        for r in rs:
            hit = np.nonzero(r.metrics["all_success"] >= 0.9)[0]
            reached.append(int(r.steps[hit[0]]) if len(hit) else None)
        out[s] = Summary(
            scenario=s,
            seeds=[r.config.seed for r in rs],
            runs=rs,
            final_success=m("all_success", lambda x: x[-1]),
            final_score=m("all_score", lambda x: x[-1]),
            final_clean_success=m("clean_success", lambda x: x[-1]),
            final_perturbed_success=m("perturbed_success", lambda x: x[-1]),
            steps_to_90=reached,
            last_score_std=m("all_score", lambda x: np.std(_last(x))),
            last_success_std=m("all_success", lambda x: np.std(_last(x))),
            success_over_training=m("all_success", np.mean),
            score_over_training=m("all_score", np.mean),
        )
    return out


# -- claims ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Part:
    """One checkable piece of a claim; value None means its scenarios were not run."""

    value: float | None
    evidence: str


@dataclasses.dataclass
class ClaimResult:
    id: str
    statement: str
    parts: list[Part]

    @property
    def verdict(self) -> str:
        tested = [p.value for p in self.parts if p.value is not None]
        if not tested:
            return NOT_TESTED
        score = float(np.mean(tested))
        verdict = REPRODUCED if score >= 1 - 1e-9 else PARTLY if score >= 0.5 else NOT_REPRODUCED
        if verdict == REPRODUCED and len(tested) < len(self.parts):
            verdict = PARTLY
        return verdict


def _conv_text(s: Summary) -> str:
    return (
        f"{s.scenario}: {int(s.converged.sum())}/{s.n} seeds converge (final success "
        f"{_pm(s.final_success)}, last-20% success std {np.mean(s.last_success_std):.3f})"
    )


def _converges(sums: dict[str, Summary], name: str, negate: bool = False) -> Part:
    if name not in sums:
        return Part(None, f"{name}: not run")
    s = sums[name]
    f = s.converged_fraction
    return Part(1 - f if negate else f, _conv_text(s))


def _less_stable(sums: dict[str, Summary], a: str, b: str) -> Part:
    missing = [x for x in (a, b) if x not in sums]
    if missing:
        return Part(None, f"{a} vs {b}: {', '.join(missing)} not run")
    sa, sb = sums[a], sums[b]
    std_a, std_b = float(np.mean(sa.last_score_std)), float(np.mean(sb.last_score_std))
    fa, fb = sa.converged_fraction, sb.converged_fraction
    less = fa < fb or (fa == fb and std_a > LESS_STABLE_FACTOR * std_b)
    return Part(
        float(less),
        f"{a} vs {b}: converge {int(sa.converged.sum())}/{sa.n} vs {int(sb.converged.sum())}/{sb.n}, "
        f"last-20% score std {std_a:.1f} vs {std_b:.1f} -> {'less' if less else 'not less'} stable",
    )


def _hurts_more(sums: dict[str, Summary], a: str, b: str) -> Part:
    missing = [x for x in (a, b) if x not in sums]
    if missing:
        return Part(None, f"{a} vs {b}: {', '.join(missing)} not run")
    sa, sb = sums[a], sums[b]
    ua, ub = float(np.mean(sa.success_over_training)), float(np.mean(sb.success_over_training))
    ca, cb = float(np.mean(sa.score_over_training)), float(np.mean(sb.score_over_training))
    worse = ua < ub - WORSE_MARGIN or (abs(ua - ub) <= WORSE_MARGIN and ca < cb)
    return Part(
        float(worse),
        f"{a} vs {b}: success over training {ua:.2f} vs {ub:.2f}, score {ca:.0f} vs {cb:.0f} -> "
        f"{a} {'hurts more' if worse else 'does not hurt more'}",
    )


CLAIMS: tuple[tuple[str, str, Callable[[dict[str, Summary]], list[Part]]], ...] = (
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
        "Actuation errors hurt more than sensing errors (each O* vs the I* with the same count and magnitude).",
        lambda s: [
            _hurts_more(s, "O" + i[1:], i)
            for i in [f"I{k}{n}" for k in "FV" for n in FIG2_COUNTS] + ["IF15-large", "IF25-multi"]
        ],
    ),
)


def evaluate_claims(sums: dict[str, Summary]) -> list[ClaimResult]:
    return [ClaimResult(cid, text, parts(sums)) for cid, text, parts in CLAIMS]


# -- figures --------------------------------------------------------------------------------


def _seed_band(runs: Sequence[RunData], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean and std over seeds of one curve (on the evaluations all seeds share)."""
    n = min(len(r.steps) for r in runs)
    ys = np.stack([r.metrics[key][:n] for r in runs])
    return runs[0].steps[:n], ys.mean(0), ys.std(0)


def plot_grid(
    sums: dict[str, Summary], layout: Sequence[Sequence[str | None]], metric: str, title: str, out: Path
) -> Path:
    """One panel per scenario: clean and perturbed group, mean +- std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    rows, cols = len(layout), max(len(r) for r in layout)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.9 * rows), squeeze=False, sharex=True, sharey=True)
    colors = {"clean": "tab:blue", "perturbed": "tab:red"}
    for i, row in enumerate(layout):
        for j in range(cols):
            ax = axes[i][j]
            name = row[j] if j < len(row) else None
            if name is None:
                ax.set_axis_off()
                continue
            if name not in sums:
                ax.text(0.5, 0.5, f"{name}: not run", ha="center", va="center", transform=ax.transAxes, color="gray")
                ax.set_title(name, fontsize=9)
                continue
            s = sums[name]
            for group, color in colors.items():
                steps, mean, std = _seed_band(s.runs, f"{group}_{metric}")
                if not np.isfinite(mean).any():
                    continue  # base has no perturbed robots
                ax.plot(steps, mean, color=color)
                ax.fill_between(steps, mean - std, mean + std, color=color, alpha=0.2)
            ax.set_title(f"{name} ({s.n} seed{'s' if s.n != 1 else ''})", fontsize=9)
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("environment steps")
    for row in axes:
        row[0].set_ylabel("success rate" if metric == "success" else "episode score")
    handles = [Line2D([], [], color=c, label=f"{g} robots (mean ± std over seeds)") for g, c in colors.items()]
    fig.legend(handles=handles, loc="upper right", fontsize=9)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def write_figures(sums: dict[str, Summary], results: Path) -> list[Path]:
    fig2 = [["base", None, None]] + [[f"{k}{n}" for n in FIG2_COUNTS] for k in FIG2_ROWS]
    fig3 = [list(FIG3[:2]), list(FIG3[2:])]
    others = [s for s in sums if s not in FIG2 + FIG3]
    layouts = [("fig2", fig2, "Fig. 2 layout: base and 12 scenarios")]
    layouts.append(("fig3", fig3, "Fig. 3 layout: large and per-robot (multi) perturbations"))
    if others:
        layouts.append(("other", [others[i : i + 3] for i in range(0, len(others), 3)], "Other scenarios"))
    paths = []
    for stem, layout, title in layouts:
        for metric in ("score", "success"):
            paths.append(plot_grid(sums, layout, metric, f"{title}: {metric}", results / f"{stem}_{metric}.png"))
    return paths


# -- the report -----------------------------------------------------------------------------


def _pm(x: np.ndarray, fmt: str = ".2f") -> str:
    return f"{np.mean(x):{fmt}} ± {np.std(x):{fmt}}"


def _steps(n: float) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k" if n >= 1e4 else f"{n:,.0f}"


def _to_90(s: Summary) -> str:
    hit = [x for x in s.steps_to_90 if x is not None]
    if not hit:
        return "—"
    text = _steps(float(np.mean(hit)))
    return text if len(hit) == s.n else f"{text} ({len(hit)}/{s.n} seeds)"


def _setup(runs: Sequence[RunData], sums: dict[str, Summary]) -> list[str]:
    complete = [r for r in runs if r.complete]
    lines = [
        f"- {len(complete)} complete runs in {len(sums)} scenarios "
        f"({len(runs) - len(complete)} incomplete runs ignored{': ' if len(runs) > len(complete) else ''}"
        f"{', '.join(r.name for r in runs if not r.complete)})."
    ]
    seeds = sorted({tuple(s.seeds) for s in sums.values()})
    lines.append(
        "- Seeds per scenario: " + "; ".join(f"{len(x)} ({', '.join(map(str, x))})" for x in seeds)
        if seeds
        else "- Seeds: none"
    )
    if complete:
        cfgs = [r.config for r in complete]
        budget = sorted({c.total_steps for c in cfgs})
        reached = sorted({int(r.steps[-1]) for r in complete})
        evals = sorted({len(r.steps) for r in complete})
        lines.append(
            f"- Steps per run: {', '.join(_steps(b) for b in budget)} asked "
            f"({', '.join(f'{x:,}' for x in reached)} env steps reached), {', '.join(map(str, evals))} evaluations "
            f"each, so the last 20 % is the last {', '.join(str(len(_last(np.zeros(n)))) for n in evals)}; "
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
    return lines


def render(results: Path) -> str:
    """The text of REPORT.md (figures are written alongside)."""
    runs = load_runs(results)
    sums = summarize(runs)
    figures = write_figures(sums, results)
    claims = evaluate_claims(sums)
    out = [f"# Sweep report: {results.name}", "", "## Setup", "", *_setup(runs, sums), ""]
    out += ["## Verdict rule", "", VERDICT_RULE, "## Claims", ""]
    out += ["| claim | the paper says | our evidence | verdict |", "| --- | --- | --- | --- |"]
    for c in claims:
        evidence = "<br>".join(p.evidence for p in c.parts)
        out.append(f"| {c.id} | {c.statement} | {evidence} | **{c.verdict}** |")
    counts = {v: sum(c.verdict == v for c in claims) for v in (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTED)}
    out += ["", "Summary: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", ""]
    out += ["## Per-scenario results", ""]
    out.append(
        "Mean ± std over seeds. Final = last evaluation. Steps to 90 %: first evaluation with "
        "`all_success` >= 0.9 (mean over the seeds that got there). Last-20 % std: std of the metric "
        "over the last 20 % of evaluations, mean over seeds."
    )
    out += [
        "",
        "| scenario | seeds | final success (all) | clean | perturbed | final score (all) | steps to 90 % "
        "| last-20 % score std | last-20 % success std | seeds converged |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in sums.values():
        pert = _pm(s.final_perturbed_success) if np.isfinite(s.final_perturbed_success).all() else "—"
        out.append(
            f"| {s.scenario} | {s.n} | {_pm(s.final_success)} | {_pm(s.final_clean_success)} | {pert} "
            f"| {_pm(s.final_score, '.0f')} | {_to_90(s)} | {np.mean(s.last_score_std):.1f} "
            f"| {np.mean(s.last_success_std):.3f} | {int(s.converged.sum())}/{s.n} |"
        )
    out += _evaluations_section(sums, load_evaluations(results, runs))
    out += ["", "## Figures", ""]
    for p in figures:
        out += [f"![{p.stem}]({p.name})", ""]
    return "\n".join(out)


def _evaluations_section(sums: dict[str, Summary], evals: dict[str, dict]) -> list[str]:
    if not evals:
        return []
    episodes = sorted({int(r["episodes_per_robot"]) for r in evals.values()})
    worst_se = max(r["all"]["success_se"] for r in evals.values())
    out = [
        "",
        "## Final policies re-evaluated",
        "",
        f"Each run's final checkpoint evaluated by `python -m kuka_mjx.evaluate` on "
        f"{', '.join(map(str, episodes))} fresh episodes per robot instead of the training evaluations' "
        f"few (largest binomial standard error of a run's `all` success: ±{worst_se:.3f}). Mean ± std over "
        "the seeds re-evaluated, then each seed's `all` success. The verdicts above do not use this table.",
        "",
        "| scenario | seeds | success (all) | clean | perturbed | per seed (all) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    missing = []
    for s in sums.values():
        rows = [evals[r.name] for r in s.runs if r.name in evals]
        missing += [r.name for r in s.runs if r.name not in evals]
        if not rows:
            continue
        group = {g: np.array([r[g]["success"] for r in rows], float) for g in run_io.GROUPS}
        pert = _pm(group["perturbed"]) if np.isfinite(group["perturbed"]).all() else "—"
        per_seed = ", ".join(f"{x:.2f}" for x in group["all"])
        out.append(
            f"| {s.scenario} | {len(rows)} | {_pm(group['all'])} | {_pm(group['clean'])} | {pert} | {per_seed} |"
        )
    if missing:
        out += ["", f"Not re-evaluated at their final step: {', '.join(missing)}."]
    return out


def write_report(results: Path) -> Path:
    text = render(results)
    path = results / "REPORT.md"
    path.write_text(text + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="sweeps.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path, help="a sweep's results directory (sweeps.run --out)")
    args = p.parse_args(argv)
    if not args.results.is_dir():
        p.error(f"{args.results} is not a directory")
    if not any(r.complete for r in load_runs(args.results)):
        p.error(f"{args.results} holds no complete run (a directory with config.json, metrics.csv, final.json)")
    try:
        path = write_report(args.results)
    except ReportError as e:
        p.error(str(e))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
