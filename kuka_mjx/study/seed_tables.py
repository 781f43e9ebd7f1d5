"""The docs' seed tables as one report: each configuration's re-evaluated success per seed, its mean
with an interval, its worst seed, and the differences the prose quotes, each with p and the
Benjamini-Hochberg and Holm adjusted p over its table.

    python -m sweeps.seeds docs/seeds.toml --out docs/SEEDS.md

The spec (TOML) names every table the docs print from `kuka_mjx.evaluate --json` files, so a
number in docs/learner.md or docs/results.md is one this report printed, not one assembled by
hand from a command line:

    [[table]]
    id = "learner"                      # the heading's anchor
    title = "base on the original arm"  # what the table measures
    groups = ["all"]                    # of all / clean / perturbed
    [[table.row]]
    name = "default"                    # what differences refer to
    label = "the default learner"       # what the report prints
    evaluations = "docs/learning-original-arm/annealed/evaluations.json"
    scenario = "base"                   # optional: only this scenario's runs
    seeds = "0-4"                       # optional: only these seeds
    runs = "BF5-m0.1-shared-*"          # optional: only runs whose directory name matches
    [[table.difference]]
    a = "default"                       # a − b, in `group`
    b = "unannealed"
    group = "all"
    paired = true                       # seed k starts from the same networks in a and b
    margin = 0.05                       # optional: a − b against −0.05 (a within 0.05 of b, or above), not 0
    family = "within"                   # optional: its own family for BH and Holm (default: the table's)
    c = "plain-47"                      # optional, with d (paired only): the contrast (a − b) − (c − d)
    d = "method-47"

A paired difference bootstraps the per-seed differences over the seeds both rows have (stats.PAIRED);
an unpaired one resamples each row's seeds apart (stats.DIFF). Means use stats.MEAN, each row
bootstrapped on its own, so the same runs read the same in every table. A table's
differences are its family for BH and Holm, or each `family` they name is. A difference with a
margin tests the dose report's "within 0.05" (study.dose_compare): shown where its interval lies
above −margin. A contrast (with c and d) asks whether one paired difference is another, e.g. an
error's cost at two magnitudes: per seed (a − b) − (c − d), bootstrapped as PAIRED over the seeds
all four rows have (seed k must start from the same networks in all four). Paths in the spec are
relative to the working directory, as `evaluate --json` wrote them. A `sweeps.dose evaluate` file
(dose.json: its records name runs, and hold a scripted limit's rows too) serves as well with
`runs`: a run is then the directory of that name beside the file, or in its `runs/` (an archive's
layout).
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

from kuka_mjx import cli, stop
from kuka_mjx.runs.config import config_from_json
from kuka_mjx.runs.rundir import write_atomic
from kuka_mjx.study import seeds as seed_summary
from kuka_mjx.study import stats
from kuka_mjx.study.dose_grid import ARCHIVE_RUNS
from kuka_mjx.study.plan import SweepError, parse_seeds
from kuka_mjx.study.results import GROUPS


class SpecError(ValueError):
    """The spec or a file it names cannot be read as asked (one line, for the command's error)."""


@dataclasses.dataclass(frozen=True)
class Row:
    name: str
    label: str
    evaluations: Path
    scenario: str | None = None
    seeds: tuple[int, ...] | None = None
    runs: str | None = None  # a glob on the run directory's name


@dataclasses.dataclass(frozen=True)
class Difference:
    a: str
    b: str
    group: str
    paired: bool
    margin: float | None = None  # the test's null is −margin (a within margin of b, or above) instead of 0
    family: str = ""  # the differences of a table sharing a family are adjusted together (BH, Holm)
    c: str | None = None  # with d: the contrast (a − b) − (c − d), paired over the seeds all four share
    d: str | None = None

    @property
    def null(self) -> float:
        return 0.0 if self.margin is None else -self.margin


@dataclasses.dataclass(frozen=True)
class Table:
    id: str
    title: str
    groups: tuple[str, ...]
    rows: tuple[Row, ...]
    differences: tuple[Difference, ...] = ()


def _keys(entry: dict, where: str, required: set[str], optional: set[str] = frozenset()) -> None:
    if not isinstance(entry, dict):
        raise SpecError(f"{where}: expected a table of keys")
    missing, unknown = required - entry.keys(), entry.keys() - required - optional
    if missing:
        raise SpecError(f"{where}: missing {', '.join(sorted(missing))}")
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")


def _text(entry: dict, key: str, where: str) -> str:
    value = entry[key]
    if not isinstance(value, str) or not value:
        raise SpecError(f"{where}: {key} must be a non-empty string")
    return value


def _row(entry: dict, where: str) -> Row:
    _keys(entry, where, {"name", "label", "evaluations"}, {"scenario", "seeds", "runs"})
    chosen = None
    if "seeds" in entry:
        try:
            chosen = tuple(parse_seeds(_text(entry, "seeds", where)))
        except SweepError as e:
            raise SpecError(f"{where}: {e}") from None
    scenario = _text(entry, "scenario", where) if "scenario" in entry else None
    runs = _text(entry, "runs", where) if "runs" in entry else None
    return Row(_text(entry, "name", where), _text(entry, "label", where), Path(_text(entry, "evaluations", where)),
               scenario, chosen, runs)  # fmt: skip


def _difference(entry: dict, where: str, names: set[str]) -> Difference:
    _keys(entry, where, {"a", "b", "group", "paired"}, {"margin", "family", "c", "d"})
    a, b, group = (_text(entry, k, where) for k in ("a", "b", "group"))
    if ("c" in entry) != ("d" in entry):
        raise SpecError(f"{where}: a contrast names both c and d: (a − b) − (c − d)")
    c, d = (_text(entry, k, where) if k in entry else None for k in ("c", "d"))
    for name in (a, b, *(n for n in (c, d) if n is not None)):
        if name not in names:
            raise SpecError(f"{where}: {name!r} is not a row of this table ({', '.join(sorted(names))})")
    if group not in GROUPS:
        raise SpecError(f"{where}: group {group!r} is not one of {', '.join(GROUPS)}")
    if not isinstance(entry["paired"], bool):
        raise SpecError(f"{where}: paired must be true or false")
    if c is not None and not entry["paired"]:
        raise SpecError(f"{where}: a contrast (c, d) is paired: seed k starts from the same networks in all four rows")
    margin = entry.get("margin")
    if margin is not None and (isinstance(margin, bool) or not isinstance(margin, int | float) or not 0 < margin < 1):
        raise SpecError(f"{where}: margin must be a number between 0 and 1, e.g. 0.05")
    family = _text(entry, "family", where) if "family" in entry else ""
    return Difference(a, b, group, entry["paired"], None if margin is None else float(margin), family, c, d)


def load_spec(path: Path) -> list[Table]:
    """The tables of a spec file (SpecError naming what is wrong)."""
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as e:
        raise SpecError(f"cannot read {path}: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{path} is not TOML: {e}") from None
    _keys(doc, str(path), {"table"})
    if not isinstance(doc["table"], list) or not doc["table"]:
        raise SpecError(f"{path}: expected one [[table]] or more")
    tables, ids = [], set()
    for i, entry in enumerate(doc["table"], 1):
        where = f"{path}: table {i}"
        _keys(entry, where, {"id", "title", "groups", "row"}, {"difference"})
        tid = _text(entry, "id", where)
        if tid in ids:
            raise SpecError(f"{where}: id {tid!r} is used twice")
        ids.add(tid)
        groups = entry["groups"]
        if not isinstance(groups, list) or not groups or any(g not in GROUPS for g in groups):
            raise SpecError(f"{where}: groups must be a list of {', '.join(GROUPS)}")
        if not isinstance(entry["row"], list) or not entry["row"]:
            raise SpecError(f"{where}: expected one [[table.row]] or more")
        rows = [_row(r, f"{where}, row {j}") for j, r in enumerate(entry["row"], 1)]
        names = [r.name for r in rows]
        if len(set(names)) != len(names):
            raise SpecError(f"{where}: two rows share a name")
        diffs = entry.get("difference", [])
        if not isinstance(diffs, list):
            raise SpecError(f"{where}: difference must be [[table.difference]] entries")
        differences = [_difference(d, f"{where}, difference {j}", set(names)) for j, d in enumerate(diffs, 1)]
        tables.append(Table(tid, _text(entry, "title", where), tuple(groups), tuple(rows), tuple(differences)))
    return tables


@dataclasses.dataclass(frozen=True)
class Seeds:
    """One row's runs: their seeds and each group's final success per seed (seed order)."""

    seeds: tuple[int, ...]
    success: dict[str, np.ndarray]


def read_row(row: Row) -> Seeds:
    """The row's runs from its evaluations file, filtered by scenario and seeds, in seed order."""
    try:
        records = json.loads(row.evaluations.read_text())
    except OSError as e:
        raise SpecError(f"row {row.name}: cannot read {row.evaluations}: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"row {row.name}: {row.evaluations} is not JSON: {e}") from None
    picked = []
    for r in records:
        try:
            if row.runs is not None and not fnmatch.fnmatchcase(Path(r["run"]).name, row.runs):
                continue
            config = config_from_json(_run_dir(row.evaluations, r["run"]))
        except (OSError, KeyError, TypeError, ValueError) as e:
            raise SpecError(f"row {row.name}: a run of {row.evaluations} has no readable config.json ({e})") from None
        if (row.scenario is None or config.scenario == row.scenario) and (
            row.seeds is None or config.seed in row.seeds
        ):
            picked.append((config.seed, r))
    if not picked:
        which = f"scenario {row.scenario or 'any'}, seeds {'any' if row.seeds is None else list(row.seeds)}"
        which += f", runs {row.runs}" if row.runs is not None else ""
        raise SpecError(f"row {row.name}: {row.evaluations} has no run of {which}")
    picked.sort(key=lambda item: item[0])
    chosen = [s for s, _ in picked]
    if len(set(chosen)) != len(chosen):
        raise SpecError(f"row {row.name}: two runs have the same seed; name a scenario")
    if row.seeds is not None and set(row.seeds) - set(chosen):
        missing = sorted(set(row.seeds) - set(chosen))
        raise SpecError(f"row {row.name}: {row.evaluations} has no run of seed(s) {missing}")
    try:
        success = {g: np.array([r[g]["success"] for _, r in picked], float) for g in _groups(picked[0][1])}
    except (KeyError, TypeError) as e:
        raise SpecError(f"row {row.name}: a record of {row.evaluations} lacks a group's success ({e})") from None
    return Seeds(tuple(chosen), success)


def _groups(record: dict) -> list[str]:
    """The groups a record holds robots of: a clean team trained alone (clean-alone) is evaluated
    on 0 perturbed episodes, so its row has no perturbed group to print or compare."""
    return [g for g in GROUPS if g in record and record[g].get("episodes", 1) != 0]


def _run_dir(evaluations: Path, run: str) -> Path:
    """A record's run directory: its path as `evaluate --json` wrote it, or a dose.json record's run
    name beside the file or in its runs/ (where `sweeps.dose archive` puts it)."""
    for where in (Path(run), evaluations.parent / run, evaluations.parent / ARCHIVE_RUNS / run):
        if (where / "config.json").is_file():
            return where
    return Path(run)


def difference(diff: Difference, data: dict[str, Seeds]) -> stats.Difference:
    """a − b in diff.group: PAIRED over the seeds both rows have, or DIFF over each row's seeds; a
    contrast (a − b) − (c − d) PAIRED over the seeds all four have. Its p is of diff.null."""
    names = [n for n in (diff.a, diff.b, diff.c, diff.d) if n is not None]
    what = " − ".join(names[:2]) + (f" − ({diff.c} − {diff.d})" if diff.c is not None else "")
    for name in names:
        if diff.group not in data[name].success:
            raise SpecError(f"difference {what}: row {name} has no {diff.group} group")
    a, b = data[diff.a], data[diff.b]
    if not diff.paired:
        return stats.compare([a.success[diff.group]], [b.success[diff.group]], null=diff.null)
    common = sorted(set.intersection(*(set(data[n].seeds) for n in names)))
    if not common:
        raise SpecError(f"difference {what} is paired but the rows share no seed")
    pick = lambda n: data[n].success[diff.group][[data[n].seeds.index(k) for k in common]]  # noqa: E731
    if diff.c is None:
        return stats.compare_paired([pick(diff.a)], [pick(diff.b)], null=diff.null)
    return stats.compare_paired([pick(diff.a) - pick(diff.b)], [pick(diff.c) - pick(diff.d)], null=diff.null)


def _row_lines(table: Table, group: str, data: dict[str, Seeds], summed: dict[str, dict[str, float]]) -> list[str]:
    lines = [
        f"| {group} group: configuration | seeds | success per seed (re-evaluated) | mean [MEAN] | IQM | worst seed |",
        "|---|---|---|---|---|---|",
    ]
    for row in table.rows:
        s = data[row.name]
        if group not in s.success:
            continue
        x, m = s.success[group], summed[row.name]
        worst = int(np.argmin(x))
        seeds = (
            f"{s.seeds[0]}–{s.seeds[-1]}"
            if list(s.seeds) == list(range(s.seeds[0], s.seeds[-1] + 1))
            else ", ".join(map(str, s.seeds))
        )
        lines.append(
            f"| {row.label} | {seeds} | {' / '.join(f'{v:.2f}' for v in x)} "
            f"| {m['mean']:.3f} [{m['ci_low']:.3f}, {m['ci_high']:.3f}] | {m['iqm']:.3f} "
            f"| s{s.seeds[worst]} {x[worst]:.3f} |"
        )
    return lines


def render_table(table: Table) -> str:
    """One table's Markdown: a block per group, then its differences with p, BH and Holm, a block
    per family (in the order the spec first names each)."""
    data = {row.name: read_row(row) for row in table.rows}
    out = [f"## {table.title}", "", f'<a id="{table.id}"></a>', ""]
    for row in table.rows:
        where = f" (scenario {row.scenario})" if row.scenario else ""
        out.append(f"- {row.label}: `{row.evaluations}`{where}")
    out.append("")
    for group in table.groups:
        present = {r.name: data[r.name].success[group] for r in table.rows if group in data[r.name].success}
        out += [*_row_lines(table, group, data, seed_summary.summaries(present, apart=True)), ""]
    families: dict[str, list[Difference]] = {}
    for d in table.differences:
        families.setdefault(d.family, []).append(d)
    label = {r.name: r.label for r in table.rows}
    for family, diffs in families.items():
        results = [difference(d, data) for d in diffs]
        p = [r.p for r in results]
        bh, holm = stats.bh(p), stats.holm(p)
        named = f" {family!r}" if family else ""
        out += [
            f"Differences (family{named}: these {len(results)}, for BH and Holm):",
            "",
            "| a − b | group | seeds | a − b [interval] | method | null | p | BH | Holm |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for d, r, q, h in zip(diffs, results, bh, holm):
            n = f"{r.n} pairs" if d.paired else f"{len(data[d.a].seeds)} vs {len(data[d.b].seeds)}"
            name = f"{label[d.a]} − {label[d.b]}"
            if d.c is not None:
                name = f"({name}) − ({label[d.c]} − {label[d.d]})"
            out.append(
                f"| {name} | {d.group} | {n} | {r.text('+.3f')} "
                f"| {'PAIRED' if d.paired else 'DIFF'} | {_null_text(d)} | {stats.p_text(r.p)} | {stats.p_text(q)} "
                f"| {stats.p_text(h)} |"
            )
        out.append("")
    return "\n".join(out)


def _null_text(d: Difference) -> str:
    return "0" if d.margin is None else f"−{d.margin:g} (within {d.margin:g})"


def render(tables: list[Table], spec: Path) -> str:
    """The whole report: every table, then the methods its intervals name."""
    head = [
        "# Seed tables",
        "",
        f"Rendered by `python -m sweeps.seeds {spec} --out <this file>` from the evaluations its spec names;",
        "the docs quote these tables. Every success is a final policy re-evaluated on fresh episodes.",
        "",
        f"- MEAN: {stats.MEAN.caption()}.",
        f"- DIFF: {stats.DIFF.caption()}.",
        f"- PAIRED: {stats.PAIRED.caption()} (seed k starts from the same networks in both rows).",
        "- p: against the null, 0 (a differs from b), or −margin (a comes within that margin of b, or above it:",
        "  shown where the interval lies above −margin); BH (Benjamini-Hochberg) and Holm adjust it over the",
        "  table's differences.",
        "",
    ]
    return "\n".join(head + [render_table(t) for t in tables])


def main(argv: list[str] | None = None) -> int:
    """sweeps.seeds; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("sweeps.seeds", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="sweeps.seeds", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", type=Path, help="the tables' spec (TOML), e.g. docs/seeds.toml")
    p.add_argument("--out", type=Path, help="write the report here (default: print it)")
    p.add_argument("--table", action="append", metavar="ID",
                   help="print only this table (repeatable): a quick read, never written over the report")  # fmt: skip
    args = p.parse_args(argv)
    if args.table and args.out is not None:
        p.error("--table prints the tables it names; --out writes the whole report: give one of them")
    try:
        tables = load_spec(args.spec)
        if args.table:
            ids = [t.id for t in tables]
            unknown = [i for i in args.table if i not in ids]
            if unknown:
                raise SpecError(f"{args.spec} has no table {unknown[0]!r} (its tables: {', '.join(ids)})")
            tables = [t for t in tables if t.id in args.table]
        text = render(tables, args.spec)
    except SpecError as e:
        print(f"sweeps.seeds: {e}", file=sys.stderr)
        return 2
    if args.out is None:
        print(text)
        return 0
    try:
        write_atomic(args.out, text + "\n")
    except OSError as e:
        print(f"sweeps.seeds: {e}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return 0
