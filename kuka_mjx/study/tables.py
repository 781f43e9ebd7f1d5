"""The report's tables, one function each: the setup, each scenario's final success, the differences
from base, the learning curves' measures, the claims and their sensitivity, and every run. Each
names the interval method under it (study/stats.py)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study import claims, stats
from kuka_mjx.study.claims import (
    LAST_FRACTION,
    NO_DIFFERENCE,
    NOT_REPRODUCED,
    NOT_TESTED,
    PARTLY,
    REPRODUCED,
    SUCCESS_MIN,
    UNDECIDED,
    ClaimResult,
)
from kuka_mjx.study.results import EVALUATIONS, GROUPS, INITIAL, RunData, Study, Summary, paper_order, set_matters


def steps(n: float) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e6 else f"{n / 1e3:.0f}k" if n >= 1e4 else f"{n:,.0f}"


def to_90(s: Summary) -> str:
    hit = [x for x in s.steps_to_90 if x is not None]
    if not hit:
        return "—"
    text = steps(float(np.mean(hit)))
    return text if len(hit) == s.n else f"{text} ({len(hit)}/{s.n} seeds)"


def setup(runs: Sequence[RunData], study: Study, evals: dict[str, dict]) -> list[str]:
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
    telling = [r for r in complete if set_matters(r.config)]
    sets = sorted({r.magnitudes for r in telling})
    recorded = any(r.recorded for r in complete)
    same = paper_order({r.config.scenario for r in complete} - {r.config.scenario for r in telling})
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
            f"- Steps per run: {', '.join(steps(b) for b in budget)} asked "
            f"({', '.join(f'{x:,}' for x in reached)} env steps reached), {', '.join(map(str, n_evals))} evaluations "
            f"each, so the last 20 % is the last {', '.join(str(claims.window(n)) for n in n_evals)}; "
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


def converged_text(s: Summary) -> str:
    k = int((s.success() >= SUCCESS_MIN).sum())
    lo, hi = stats.wilson(k / s.n, s.n) if s.n else (math.nan, math.nan)
    return f"{k}/{s.n} [{lo:.2f}, {hi:.2f}]" if s.n else "—"


def final_tables(study: Study) -> list[str]:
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
        out.append(f"| {name} | {s.n} | {s.source} | {' | '.join(cells)} | {converged_text(s)} |")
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


def diff_cell(d: stats.Difference, na: int, nb: int, p_bh: float, p_holm: float) -> str:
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


def against_base(study: Study) -> list[str]:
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
        cells = [diff_cell(d, s.n, base.n, *next(adjusted)) for d in diffs]
        out.append(f"| {name} | {' | '.join(cells)} |")
    return out


def curves_table(study: Study) -> list[str]:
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
            f"| {n} | {s.n} | {to_90(s)} | {est[(n, 'raw')]['mean'].text('.3f')} | {np.mean(floor):.3f} "
            f"| {share:.0%} | {est[(n, 'excess')]['mean'].text('.3f')} | {np.mean(first):.2f} "
            f"(min {np.min(first):.2f}) | {init_text} | {int(flat.sum())}/{s.n} |"
        )
    return out


def claims_table(results: Sequence[ClaimResult]) -> list[str]:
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
        out.append(f"| {c.id} | {c.statement} | {tested} | {evidence} | **{c.verdict}** | {c.holm} | {c.uncorrected} |")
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


def sensitivity_table(by_level: dict[float, list[ClaimResult]]) -> list[str]:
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


def runs_table(study: Study) -> list[str]:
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
