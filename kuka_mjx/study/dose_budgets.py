"""Does a shorter training budget give the dose grid the paper budget's verdicts? Two evaluated grid
sweeps (`sweeps.dose evaluate`) of the same cells at two budgets, e.g. 2M and 4M env steps, compared
cell by cell (`python -m sweeps.dose budgets SHORT LONG`).

For each shared-policy cell (kind, count, magnitude) and group that both sweeps hold:

- each budget's *verdict* on the cell: *broken* where the group's success minus its own budget's
  base, seed-paired, lies below -BREAK_DROP, *intact* where it lies above, else *undecided*
  (the same drop the breaking magnitude reads; each test is against -BREAK_DROP, not 0);
- the change long - short, seed-paired (seed k starts both runs from the same networks; the
  budgets differ in how long they train and in the learning-rate schedule that follows from it);
- whether the verdicts *agree*: both decided and equal; *differ*: both decided and unequal.

Every interval is stats.PAIRED. Holm adjusts the verdict tests of both budgets together, and the
changes apart (two questions, two families); a verdict is drawn only from an adjusted p-value.
Below the table, each (kind, count, group)'s breaking magnitude at both budgets, over the
magnitudes both hold (stats.CROSSING).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx.runs.config import RunError
from kuka_mjx.study import stats
from kuka_mjx.study.dose_breaking import BREAK_DROP, breaking
from kuka_mjx.study.dose_compare import decided, paired
from kuka_mjx.study.dose_grid import GROUPS, Cell, cell_name, cells, parse_run, read_rows
from kuka_mjx.study.files import DOSE_FILE
from kuka_mjx.study.stats import p_text


def render(short: Path, long: Path, reps: int = stats.REPS) -> str:
    """The Markdown comparison of the grid cells `short` and `long` both hold."""
    base_s, cells_s = cells(short)
    base_l, cells_l = cells(long)
    by_key = {(c.kind, c.count, c.magnitude): c for c in cells_l if c.control is None}
    pairs = [(c, by_key[k]) for c in cells_s if c.control is None and (k := (c.kind, c.count, c.magnitude)) in by_key]
    if not pairs:
        raise RunError(f"{short} and {long} hold no grid cell in common (evaluate both with sweeps.dose evaluate)")
    rows = []  # (cell, group, short vs base, long vs base, long - short)
    for a, b in pairs:
        for g in GROUPS:
            if not (np.isfinite(a.success[g]).any() and np.isfinite(b.success[g]).any()):
                continue  # a group without robots (count 30's clean group)
            rows.append((a, g, _vs_base(a, g, base_s, reps), _vs_base(b, g, base_l, reps), paired(b, a, g, g, reps)))
    # Two families, two questions: is each cell broken at each budget; did training longer change it.
    verdict_p = stats.holm([d.p for *_, s, lo, _ in rows for d in (s, lo)]).reshape(-1, 2)
    change_p = stats.holm([ch.p for *_, ch in rows])
    out = [
        f"# Budgets: {short.name} ({_budget(short)}) against {long.name} ({_budget(long)})",
        "",
        f"Each budget's verdict on a cell: the group's success minus its budget's base, seed-paired, against "
        f"−{BREAK_DROP}: *broken* below, *intact* above, *undecided* when neither holds; then the change "
        f"{long.name} − {short.name}, seed-paired. Intervals: {stats.PAIRED.caption()}. Holm over the "
        f"{np.isfinite(verdict_p).sum()} verdict tests of this table, and apart over its "
        f"{np.isfinite(change_p).sum()} changes (p against 0); a verdict needs an adjusted p < 0.05 and "
        f"{stats.MIN_SEEDS} seeds.",
        "",
        f"| cell | group | {short.name} − base | verdict | {long.name} − base | verdict | change | its Holm p "
        "| verdicts |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    tally = {"agree": 0, "differ": 0, "—": 0}
    for (c, g, s, lo, ch), adj, adj_change in zip(rows, verdict_p, change_p):
        vs, vl = verdict(s, adj[0]), verdict(lo, adj[1])
        match = "—" if "undecided" in (vs, vl) else "agree" if vs == vl else "differ"
        tally[match] += 1
        out.append(
            f"| {cell_name(c.kind, c.count, c.magnitude)} | {g} | {s.text('+.2f')} ({s.n}) | {vs} | "
            f"{lo.text('+.2f')} ({lo.n}) | {vl} | {ch.text('+.2f')} ({ch.n}) | {p_text(adj_change)} | {match} |"
        )
    out += [
        "",
        f"Verdicts, of {len(rows)} rows: {tally['agree']} agree, {tally['differ']} differ, {tally['—']} undecided "
        "at one budget or both.",
        "",
    ]
    return "\n".join(out + _breaking_table(short, long, pairs, base_s, base_l, reps))


def _budget(results: Path) -> str:
    """The env steps the grid's shared runs trained for, as dose.json recorded them."""
    steps = set()
    for r in read_rows(results / DOSE_FILE):
        g = parse_run(r["run"])
        if g is not None and g.kind is not None and g.control is None and "env_steps" in r:
            steps.add(int(r["env_steps"]))
    return " / ".join(f"{s:,}" for s in sorted(steps)) + " env steps" if steps else "env steps not recorded"


def verdict(d: stats.Difference, adjusted_p: float) -> str:
    """broken / intact / undecided for a cell's difference from base, tested against -BREAK_DROP."""
    if not decided(d, adjusted_p):
        return "undecided"
    return "broken" if d.value < -BREAK_DROP else "intact"


def _vs_base(c: Cell, group: str, base: dict[int, float], reps: int) -> stats.Difference:
    seeds = [k for k in c.seeds if k in base]
    x = np.array([c.success[group][c.seeds.index(k)] for k in seeds])
    return stats.compare_paired([x], [np.array([base[k] for k in seeds])], reps, null=-BREAK_DROP)


def _breaking_table(
    short: Path, long: Path, pairs: Sequence[tuple[Cell, Cell]], base_s: dict, base_l: dict, reps: int
) -> list[str]:
    out = [
        f"Breaking magnitude over the magnitudes both budgets hold [{stats.CROSSING.caption()}]:",
        "",
        f"| kind | count | group | magnitudes | {short.name} | {long.name} |",
        "|---|---|---|---|---|---|",
    ]
    for kind, count in sorted({(a.kind, a.count) for a, _ in pairs}):
        row = sorted((p for p in pairs if (p[0].kind, p[0].count) == (kind, count)), key=lambda p: p[0].magnitude)
        for g in GROUPS:
            if not all(np.isfinite(c.success[g]).any() for p in row for c in p):
                continue
            unit = pert.KIND_BY_NAME[kind].unit
            a = breaking([p[0] for p in row], g, base_s, reps).text(unit)
            b = breaking([p[1] for p in row], g, base_l, reps).text(unit)
            mags = ", ".join(f"{p[0].magnitude:g}" for p in row)
            out.append(f"| {kind} | {count} | {g} | {mags} | {a} | {b} |")
    return out + [""]
