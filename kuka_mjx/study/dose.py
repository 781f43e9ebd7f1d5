"""Dose-response: at which magnitude each error kind breaks the shared policy, per group and count.

A grid sweep (`sweeps.run --magnitudes-grid OF:0.00025..0.005x5 --counts 5,15,30 --scenarios base`)
leaves runs named `<kind><count>-m<magnitude>-s<seed>` beside `base-s<seed>`. Two steps read them:

1. `evaluate` (study/dose_eval.py) re-evaluates every complete run's final policy twice, `episodes` per robot each: on
   30 clean robots (the clean group's condition) and on 30 robots all under the run's error at the
   run's magnitude (the perturbed group's). The shared policy acts on each robot alone, so 30
   robots under the error are 30 draws of the perturbed group's condition, and 20 episodes per
   robot give 600 episodes per group whatever the count (a group of 5 robots at 20 episodes has
   100). One evaluation seed for every run: every run meets the same block poses. The rows go to
   RESULTS/dose.json, written after each run, so an interrupted evaluation resumes. A control run
   (study/controls.py) is evaluated on its own robots and errors instead. A robot whose observation
   remembers the last episode (last-reach) plays one unscored episode before each scored one, so the
   scored reach is its second; `--unscored N` scores another (N = 2: its third) of those runs alone,
   into RESULTS/dose-unscored<N>.json.
2. `cells` (what the runs' names say: study/dose_grid.py) and `render` turn dose.json into each
   group's mean success over seeds per (kind, count,
   magnitude) with its interval (stats.MEAN), its seed-paired difference from base (stats.PAIRED:
   seed k starts from the same networks in every run), and the *breaking magnitude*: where the
   group's mean success, interpolated log-linearly between grid magnitudes, first falls more than
   `BREAK_DROP` below base's (study/dose_breaking.py). Its interval (stats.CROSSING) resamples the
   seeds, the same resample for every magnitude and for base, and reads the crossing again.

`budgets SHORT LONG` compares two evaluated grids of different budgets cell by cell (study/dose_budgets.py).
`archive RESULTS DEST` copies what `report` and `budgets` read (dose.json, each run's config, metrics
and final files, no checkpoint) to DEST, which they then read as they read RESULTS (study/dose_grid.py).
`borrow SOURCE DEST --runs GLOBS` copies evaluated runs and their rows (references: base, the shared
run, all perturbed, a limit) into a new results directory, so that new controls train and are
reported beside them without training them again; the report names what was borrowed.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import cli, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach_config import ReachConfig
from kuka_mjx.runs.cache import enable_compilation_cache
from kuka_mjx.runs.config import RunError, TrainConfig, config_from_json
from kuka_mjx.runs.rundir import replace_atomic, write_atomic
from kuka_mjx.study import dose_budgets, dose_compare, stats
from kuka_mjx.study.controls import CONTROLS
from kuka_mjx.study.dose_breaking import BREAK_DROP, Breaking, breaking, crossing
from kuka_mjx.study.dose_eval import MAX_UNSCORED, evaluate
from kuka_mjx.study.dose_grid import (
    GROUPS,
    Cell,
    GridRun,
    archive,
    borrow,
    borrowed,
    cell_name,
    cells,
    clean_alone,
    grid_runs,
    limits,
    parse_run,
)
from kuka_mjx.study.files import BORROWED_FILE, DOSE_FILE, DOSE_REPORT

__all__ = [  # the grid's and the evaluation's names, used through this module by the tests
    "BREAK_DROP", "DOSE_FILE", "GROUPS", "Breaking", "Cell", "GridRun", "archive", "breaking", "cells", "clean_alone",
    "crossing",
    "evaluate", "grid_runs", "limits", "main", "parse_run", "render",
]  # fmt: skip

# -- the report ----------------------------------------------------------------------------------


def _rows(found: Sequence[Cell]) -> dict[tuple[str, int], list[Cell]]:
    """The cells by (kind, count), each row in increasing magnitude."""
    out: dict[tuple[str, int], list[Cell]] = {}
    for c in sorted(found, key=lambda c: (c.kind, c.count, c.magnitude)):
        out.setdefault((c.kind, c.count), []).append(c)
    return out


def _unit(kind: str) -> str:
    return pert.KIND_BY_NAME[kind].unit


def _offsets_text(configs: dict[str, TrainConfig]) -> str:
    """A sentence naming the runs (`configs`: each grid run's, by name) whose perturbed robots each
    carry their own signs (TrainConfig.offsets), or "" where every run's robots of a term are alike."""
    own = [name for name, c in configs.items() if c.offsets != pert.DEFAULT_OFFSETS]
    if not own:
        return ""
    return (
        f" Per-robot offsets in {len(own)} of the {len(configs)} runs: each element an error hits is ±m, its sign "
        "fixed by the robot's index (perturbations.offset_signs), so the perturbed robots differ from each other."
    )


def _observation_text(configs: dict[str, TrainConfig]) -> str:
    """A sentence naming the grid runs (not the controls, which name theirs: study/controls.py) whose
    policy observes more than the paper's 9 values, or "" where none does."""
    runs = {name: c for name, c in configs.items() if parse_run(name).control is None}
    seen: dict[str, list[str]] = {}
    for name, c in runs.items():
        if c.env.observation != ReachConfig.observation:
            seen.setdefault(c.env.observation, []).append(name)
    if not seen:
        return ""
    parts = [f"`{o}` in {len(names)} ({', '.join(_families(names))})" for o, names in sorted(seen.items())]
    return (
        f" Observation other than the paper's in {sum(map(len, seen.values()))} of the {len(runs)} grid runs: "
        + "; ".join(parts)
        + " (TrainConfig.observation)."
    )


def _families(names: list[str]) -> list[str]:
    """Run names without their seed, each once: EF30-m0.1-s0, EF30-m0.1-s1 -> EF30-m0.1."""
    return list(dict.fromkeys(re.sub(r"-s[0-9]+$", "", n) for n in names))


def render(results: Path, reps: int = stats.REPS, figures: bool = True) -> str:
    """The text of RESULTS/DOSE.md; the phase maps are written beside it unless `figures` is False."""
    base, every = cells(results)
    found = [c for c in every if c.control is None]  # the shared policy's: the maps and breaking magnitudes
    if not every:
        raise RunError(f"{results / DOSE_FILE} holds no grid run (run `python -m sweeps.dose evaluate` first)")
    rows = _rows(found)
    limit = limits(results)
    # each cell bootstrapped on its own, so that a cell's interval stays put as cells join the grid
    est = stats.estimates_apart(
        {(c.kind, c.count, c.magnitude, c.control, g): c.success[g] for c in every for g in GROUPS}, reps
    )
    base_text = "none here"  # a sweep of controls alone (sweeps.run --controls-only)
    if base:
        base_est = stats.estimates({"base": np.array([base[k] for k in sorted(base)])}, reps)["base"]["mean"]
        base_text = base_est.text(".3f")
    configs = {r.name: config_from_json(r) for r in grid_runs(results)}  # read once for the header's notes
    out = [
        f"# Dose-response: {results.name}",
        "",
        f"Each policy re-evaluated on clean robots and on robots all under its error ({DOSE_FILE}). "
        f"Base (clean, {len(base)} seeds): {base_text}. Cells: mean success over seeds "
        f"[{stats.MEAN.caption()}; each cell bootstrapped on its own] (seeds). "
        "Breaking magnitude: where the group's mean success, interpolated "
        f"in log magnitude, first falls {BREAK_DROP} below base's, seed-paired; interval: {stats.CROSSING.caption()}. "
        f"Scripted limit (envs/scripted.py: a controller that knows its error and the true state; at 1.00 the "
        f"task is possible, below it a lower bound of what is, which a learner may exceed): success over "
        f"its episodes, every robot under the error; interval: {stats.RATE.caption()}."
        + _offsets_text(configs)
        + _observation_text(configs)
        + _borrowed_text(results),
        "",
    ]
    for kind in sorted({k for k, _ in rows}):
        mags = sorted({c.magnitude for c in found if c.kind == kind})
        out += [f"## {kind} ({pert.KIND_BY_NAME[kind].channel}; magnitude in {_unit(kind) or 'a fraction'})", ""]
        out += ["| count | group | " + " | ".join(f"{m:g}" for m in mags) + " | breaking magnitude |"]
        out += ["|---|---|" + "---|" * len(mags) + "---|"]
        for (k, count), row in rows.items():
            if k != kind:
                continue
            for g in GROUPS:
                by_mag = {c.magnitude: c for c in row}
                cell_text = [
                    est[(kind, count, m, None, g)]["mean"].text(".2f") + f" ({len(by_mag[m].seeds)})"
                    if m in by_mag
                    else ""
                    for m in mags
                ]
                if all(t.startswith("—") or not t for t in cell_text):
                    continue
                brk = breaking(row, g, base, reps).text(_unit(kind))
                out.append(f"| {count} | {g} | " + " | ".join(cell_text) + f" | {brk} |")
        if any((kind, m) in limit for m in mags):
            cells_text = []
            for m in mags:
                p, n = limit.get((kind, m), (math.nan, 0))
                lo, hi = stats.wilson(p, n) if n else (math.nan, math.nan)
                cells_text.append(f"{p:.2f} [{lo:.2f}, {hi:.2f}] ({n} ep.)" if n else "")
            out.append("| any | scripted limit | " + " | ".join(cells_text) + " | — |")
        out.append("")
        if figures:
            png = _phase_map(results, kind, rows, est)
            caption = f"*{png.stem}: mean success per group and its interval; {stats.MEAN.caption()}.*"
            out += [f"![{png.stem}]({png.name})", "", caption, ""]
    out += dose_compare.minority_tests(found, reps=reps)
    out += dose_compare.clean_alone_tests(found, clean_alone(results), reps=reps)
    out += _controls_table(every, est, limit)
    out += dose_compare.controls_tests(every, reps) + dose_compare.method_tests(every, reps)
    return "\n".join(out)


def _controls_table(every: Sequence[Cell], est: dict, limit: dict) -> list[str]:
    """Shared vs each control (study.controls) vs all perturbed vs the scripted limit, for the perturbed
    group of every (kind, count, magnitude) that has a control, and the clean group beside it."""
    controlled = sorted({(c.kind, c.count, c.magnitude) for c in every if c.control is not None})
    if not controlled:
        return []
    have = [k for k in CONTROLS if any(c.control == k for c in every)]

    def cell(kind: str, count: int, magnitude: float, control: str | None, group: str) -> str:
        e = est.get((kind, count, magnitude, control, group), {}).get("mean")
        return "" if e is None or math.isnan(e.value) else f"{e.text('.2f')} ({e.n})"

    out = [
        "## Controls",
        "",
        "Success of the perturbed group (and of the clean one beside it), mean over seeds "
        f"[{stats.MEAN.caption()}] (seeds). *shared*: the grid's run; "
        + "; ".join(f"*{k}*: {CONTROLS[k]}" for k in have)
        + f"; *all perturbed*: the grid's count of {pert.DEFAULT_ROBOTS} at that magnitude; *limit*: the scripted "
        f"controller [{stats.RATE.caption()}]. A control is evaluated on its own robots and errors, at least as many "
        "episodes per group as a shared run's.",
        "",
        "| cell | group | shared | " + " | ".join(have) + " | all perturbed | limit |",
        "|---|---|---|" + "---|" * len(have) + "---|---|",
    ]
    for kind, count, m in controlled:
        p, n = limit.get((kind, m), (math.nan, 0))
        lo, hi = stats.wilson(p, n) if n else (math.nan, math.nan)
        limit_text = f"{p:.2f} [{lo:.2f}, {hi:.2f}] ({n} ep.)" if n else ""
        name = cell_name(kind, count, m)
        for g in GROUPS:
            controls = [cell(kind, count, m, k, g) for k in have]
            every_text = cell(kind, pert.DEFAULT_ROBOTS, m, None, g) if g == "perturbed" else ""
            shared = cell(kind, count, m, None, g)
            if not shared and not any(controls):
                continue
            tail = [every_text, limit_text if g == "perturbed" else ""]
            out.append(f"| {name} | {g} | {shared} | " + " | ".join(controls + tail) + " |")
    return out + [""]


def _phase_map(results: Path, kind: str, rows: dict[tuple[str, int], list[Cell]], est: dict) -> Path:
    """One heat map per group: count (rows) x magnitude (columns) -> mean success, its interval in the cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted(c for k, c in rows if k == kind)
    mags = sorted({c.magnitude for (k, _), row in rows.items() if k == kind for c in row})
    fig, axes = plt.subplots(1, 2, figsize=(2.2 + 1.3 * len(mags) * 2, 1.2 + 0.7 * len(counts)), squeeze=False)
    for ax, g in zip(axes[0], GROUPS):
        grid = np.full((len(counts), len(mags)), np.nan)
        for i, n in enumerate(counts):
            for j, m in enumerate(mags):
                e = est.get((kind, n, m, None, g), {}).get("mean")
                if e is not None and math.isfinite(e.value):
                    grid[i, j] = e.value
                    ax.text(j, i, f"{e.value:.2f}\n[{e.low:.2f}, {e.high:.2f}]", ha="center", va="center", fontsize=7)
        ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        ax.set_xticks(range(len(mags)), [f"{m:g}" for m in mags], fontsize=7)
        ax.set_yticks(range(len(counts)), [str(n) for n in counts])
        ax.set_xlabel(f"{kind} magnitude ({_unit(kind) or 'fraction'})")
        ax.set_ylabel("perturbed robots")
        ax.set_title(f"{g} group")
    fig.tight_layout()
    path = results / f"dose_{kind}.png"
    try:
        replace_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
    return path


def _borrowed_text(results: Path) -> str:
    """Which runs came from another report (sweeps.dose borrow): their tests here are this report's
    own family, so a difference judged there may be judged here again, beside the new runs."""
    parts = []
    for source, names in borrowed(results).items():
        families: dict[str, list[int]] = {}
        for n in sorted(names):
            g = parse_run(n)
            if g is None:  # a scripted limit's row: no seed
                families.setdefault(n, [])
            else:
                families.setdefault(n.rsplit("-s", 1)[0], []).append(g.seed)
        listed = ", ".join(f"{stem} (seeds {_seed_list(seeds)})" if seeds else stem for stem, seeds in families.items())
        parts.append(f"{len(names)} from {source}: {listed}")
    if not parts:
        return ""
    return (
        " Runs and rows borrowed from other reports (copied with their evaluations, as `sweeps.dose borrow`"
        " does): "
        + "; ".join(parts)
        + ". This report's tests are its own Holm families, so a test of theirs may be judged here again."
    )


def _seed_list(seeds: list[int]) -> str:
    seeds = sorted(seeds)
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


# -- command line (python -m sweeps.dose) ----------------------------------------------------------


def _globs(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected a comma list of run-name globs")
    return names


def main(argv: list[str] | None = None) -> int:
    """sweeps.dose; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("sweeps.dose", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="sweeps.dose", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "step",
        choices=("evaluate", "report", "budgets", "archive", "borrow"),
        help="evaluate the grid's runs, write DOSE.md, compare two budgets' verdicts (print them), copy"
        " what the report reads to another directory, or copy evaluated runs (--runs) into a new results"
        " directory to train beside",
    )
    p.add_argument(
        "results",
        type=Path,
        nargs="+",
        help="a grid sweep's results directory (sweeps.run --magnitudes-grid) or an archive of one;"
        " budgets: SHORT LONG; archive: RESULTS DEST; borrow: SOURCE DEST",
    )
    p.add_argument("--runs", type=_globs, help="borrow: the runs (and limit rows) to copy, a comma list of"
                   " name globs, e.g. 'base-s*,EF5-m0.1-s*,limit-*'; evaluate: only the runs they match"
                   " (and no limit rows)")  # fmt: skip
    p.add_argument("--episodes", type=cli.bounded(1, validate.MAX_EPISODES), default=20,
                   help="evaluate: episodes per robot in each condition (default 20: 600 per group)")  # fmt: skip
    p.add_argument("--seed", type=cli.bounded(0, validate.MAX_SEED), default=1000,
                   help="evaluate: evaluation seed, the block poses drawn (default 1000)")  # fmt: skip
    p.add_argument("--unscored", type=cli.bounded(0, MAX_UNSCORED), default=1,
                   help="evaluate: episodes a robot whose observation remembers the last (last-reach) plays"
                   " before each scored one (default 1: the scored reach is its second; 2: its third; 0: its"
                   " blind first); another than 1 evaluates only those runs, into dose-unscored<N>.json")  # fmt: skip
    p.add_argument("--reps", type=cli.bounded(100, 1_000_000), default=stats.REPS,
                   help=f"report: bootstrap resamples per interval (default {stats.REPS})")  # fmt: skip
    args = p.parse_args(argv)
    takes = {
        "budgets": "two results directories, SHORT LONG",
        "archive": "two directories, RESULTS DEST",
        "borrow": "two directories, SOURCE DEST",
    }
    if len(args.results) != (2 if args.step in takes else 1):
        p.error(f"{args.step} takes {takes.get(args.step, 'one results directory')}")
    if args.step == "borrow" and args.runs is None:
        p.error("borrow needs --runs: which runs to copy")
    if args.runs is not None and args.step not in ("borrow", "evaluate"):
        p.error("--runs goes with borrow or evaluate")
    if args.unscored != 1 and args.step != "evaluate":
        p.error("--unscored goes with evaluate")
    for d in args.results[:1] if args.step in ("archive", "borrow") else args.results:  # they make DEST
        if not d.is_dir():
            p.error(f"{d} is not a directory")
    results = args.results[0]
    try:
        if args.step == "evaluate":
            enable_compilation_cache()
            evaluate(results, args.episodes, args.seed, unscored=args.unscored, runs=args.runs)
        elif args.step == "budgets":
            print(dose_budgets.render(*args.results, reps=args.reps))
        elif args.step == "borrow":
            dest = args.results[1]
            names = borrow(results, dest, args.runs)
            print(f"borrowed {len(names)} run(s) and row(s) from {results} into {dest} ({dest / BORROWED_FILE})")
        elif args.step == "archive":
            dest = args.results[1]
            print(f"archived {archive(results, dest)} run(s) and the evaluations to {dest}")
        else:
            path = results / DOSE_REPORT
            write_atomic(path, render(results, args.reps) + "\n")
            print(f"wrote {path}")
    except RunError as e:
        p.error(str(e))
    except OSError as e:  # a full disk: the file named
        p.error(f"cannot write {e.filename or results} ({e.strerror or e})")
    return 0
