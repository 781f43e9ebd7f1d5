"""A dose-response grid's runs: what their names say (GridRun), the cells they fill, and the
evaluations file (dose.json) both `sweeps.dose` steps share, read back into cells and the
scripted limit's rows; and the archive (`sweeps.dose archive`), the part of a results directory
that the report needs, small enough to keep in a repository."""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import math
import re
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx.runs.config import RunError, config_from_json, is_complete
from kuka_mjx.runs.rundir import replace_atomic, write_atomic
from kuka_mjx.study.controls import CLEAN_ALONE
from kuka_mjx.study.files import BORROWED_FILE, DOSE_FILE, DOSE_REPORT, UNSCORED_FILE
from kuka_mjx.study.plan import RUN_DIR

ARCHIVE_RUNS = "runs"  # an archive keeps its runs in this folder, not beside dose.json
ARCHIVED_RUN_FILES = ("config.json", "metrics.csv", "final.json")  # no checkpoint: a run's ~2 MB
GROUPS = ("clean", "perturbed")
_KIND_COUNT = re.compile(r"^(?P<kind>[A-Z]{2})(?P<count>[0-9]+)$")
_CLEAN_TEAM = re.compile(r"^base(?P<robots>[0-9]+)$")  # study.controls' clean-alone: `base15-clean-alone-s0`


@dataclasses.dataclass(frozen=True)
class GridRun:
    """What a grid sweep's run directory name says: base (kind None) or a grid cell, maybe a control.
    A clean-alone run is base's kind with `count` its clean robots."""

    kind: str | None
    count: int
    magnitude: float
    control: str | None
    seed: int


def parse_run(name: str) -> GridRun | None:
    """A grid sweep's run name (sweep.RUN_DIR): `base-s0`, `OF5-m0.005-s0`, `OF5-m0.005-alone-s0`; else None."""
    m = RUN_DIR.match(name)
    if m is None:
        return None
    if m["scenario"] == "base" and m["magnitude"] is None:
        return GridRun(None, 0, 0.0, m["control"], int(m["seed"]))
    team = _CLEAN_TEAM.match(m["scenario"])
    if team is not None and m["control"] == CLEAN_ALONE and m["magnitude"] is None:  # count: its clean robots
        return GridRun(None, int(team["robots"]), 0.0, CLEAN_ALONE, int(m["seed"]))
    kc = _KIND_COUNT.match(m["scenario"])
    if kc is None or m["magnitude"] is None:
        return None
    return GridRun(kc["kind"], int(kc["count"]), float(m["magnitude"]), m["control"], int(m["seed"]))


@dataclasses.dataclass(frozen=True)
class Cell:
    """One (kind, count, magnitude): its seeds' success per group (nan: the group has no robots)."""

    kind: str
    count: int
    magnitude: float
    seeds: tuple[int, ...]
    success: dict[str, np.ndarray]
    control: str | None = None  # study.controls: None is the shared policy itself


def cell_name(kind: str, count: int, magnitude: float) -> str:
    """How the report's tables name a cell: 'OF5 at 0.005 m'."""
    return f"{kind}{count} at {magnitude:g} {pert.KIND_BY_NAME[kind].unit}".rstrip()


def grid_runs(results: Path) -> list[Path]:
    """The complete grid and base runs under `results` (a sweep's --out), or under its `runs/` (an
    archive: `archive`), by name."""
    folders = [results] + ([results / ARCHIVE_RUNS] if (results / ARCHIVE_RUNS).is_dir() else [])
    named = sorted((p for d in folders for p in d.iterdir() if parse_run(p.name) is not None), key=lambda p: p.name)
    return [p for p in named if p.is_dir() and is_complete(p)]


def archive(results: Path, dest: Path) -> int:
    """Copy what the report needs of `results` to `dest`: each complete grid run's small files
    (ARCHIVED_RUN_FILES) to DEST/runs/<run>/, and dose.json (and any dose-unscored<N>.json), DOSE.md and
    the phase maps beside them.
    `report` and `budgets` then read `dest` as they read `results`; `evaluate` cannot (no policy).
    Refuses, changing nothing, when DEST/dose.json (or a dose-unscored<N>.json) holds an evaluation
    that the same file of RESULTS lacks (the copy would drop it). Returns the number of runs copied."""
    if dest.resolve() == results.resolve():
        raise RunError(f"{dest} is the results directory itself; archive into another directory")
    mine = read_rows(results / DOSE_FILE)
    if not mine:
        raise RunError(f"{results / DOSE_FILE} holds no evaluation (run `python -m sweeps.dose evaluate` first)")
    for name in [DOSE_FILE] + [p.name for p in sorted(dest.glob(UNSCORED_FILE.format("*")))]:
        theirs = mine if name == DOSE_FILE else read_rows(results / name)
        lost = sorted({r["run"] for r in read_rows(dest / name)} - {r["run"] for r in theirs})
        if lost:
            raise RunError(
                f"{dest / name} holds {len(lost)} evaluation(s) that {results / name} lacks ({lost[0]}, ...);"
                " copy them into the results directory first"
            )
    runs = grid_runs(results)
    copies = [(run / name, dest / ARCHIVE_RUNS / run.name / name) for run in runs for name in ARCHIVED_RUN_FILES]
    copies += [
        (path, dest / path.name) for path in (results / DOSE_FILE, results / DOSE_REPORT, results / BORROWED_FILE)
    ]
    copies += [(path, dest / path.name) for path in sorted(results.glob(UNSCORED_FILE.format("*")))]
    copies += [(path, dest / path.name) for path in sorted(results.glob("dose_*.png"))]
    for src, dst in copies:
        if src.is_file():  # each file whole or not at all (a full disk leaves the old copy)
            dst.parent.mkdir(parents=True, exist_ok=True)
            replace_atomic(dst, lambda tmp, src=src: shutil.copyfile(src, tmp))
    return len(runs)


def pick(names: Iterable[str], patterns: Sequence[str]) -> tuple[list[str], list[str]]:
    """The names that match a glob of `patterns`, once each (by pattern, then by name), and the
    patterns that match none: `borrow` and `evaluate --runs` refuse a glob that names nothing."""
    names = sorted(names)
    picked: dict[str, None] = {}
    unmatched = []
    for pattern in patterns:
        hit = [n for n in names if fnmatch.fnmatchcase(n, pattern)]
        picked |= dict.fromkeys(hit)
        if not hit:
            unmatched.append(pattern)
    return list(picked), unmatched


def borrow(source: Path, dest: Path, patterns: list[str]) -> list[str]:
    """Copy `source`'s evaluated runs whose names match a glob of `patterns` into `dest` (a results
    directory, made if absent), with their dose.json rows; a scripted limit's row (`limit-EF-m0.1`)
    comes by name too. New runs trained into `dest` beside them (`sweeps.run ... --out DEST`) are then
    reported against them without retraining. A run comes whole from a results directory (its
    policy too) or as its archived files from an archive. DEST/borrowed.json keeps where each came
    from, and the report names them. Refuses, changing nothing, when a pattern matches no row, a
    matched row has no complete run in `source`, or `dest` already holds a run or row of that name. Returns
    the names copied."""
    if dest.resolve() == source.resolve():
        raise RunError(f"{dest} is the source itself; borrow into another directory")
    rows = {r["run"]: r for r in read_rows(source / DOSE_FILE)}
    runs = {p.name: p for p in grid_runs(source)}
    picked, unmatched = pick(rows, patterns)
    if unmatched:
        raise RunError(f"no evaluated run or row of {source / DOSE_FILE} matches {unmatched[0]!r}")
    missing = [n for n in picked if n not in runs and not _LIMIT_ROW.match(n)]
    if missing:
        raise RunError(f"{source} has a row but no complete run directory for {missing[0]} ({len(missing)} in all)")
    mine = read_rows(dest / DOSE_FILE)
    taken = sorted({r["run"] for r in mine} & set(picked) | {n for n in picked if (dest / n).exists()})
    if taken:
        raise RunError(f"{dest} already holds {taken[0]} ({len(taken)} of the runs asked); nothing copied")
    record = _read_borrowed(dest) + [{"run": n, "from": str(source)} for n in picked]  # before any copy
    dest.mkdir(parents=True, exist_ok=True)
    staged = [(runs[n], dest / (n + ".tmp"), dest / n) for n in picked if n in runs]
    try:  # every run copied under a temporary name first: a full disk leaves DEST as it was
        for src, tmp, _ in staged:
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(src, tmp)
    except OSError:
        for _, tmp, _ in staged:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    for _, tmp, final in staged:
        tmp.rename(final)
    write_atomic(dest / DOSE_FILE, json.dumps(mine + [rows[n] for n in picked], indent=1) + "\n")
    write_atomic(dest / BORROWED_FILE, json.dumps(record, indent=1) + "\n")
    return list(picked)


def borrowed(results: Path) -> dict[str, list[str]]:
    """The borrowed runs' names by the report they came from (RESULTS/borrowed.json; {} if none)."""
    out: dict[str, list[str]] = {}
    for r in _read_borrowed(results):
        out.setdefault(r["from"], []).append(r["run"])
    return out


def _read_borrowed(results: Path) -> list[dict]:
    path = results / BORROWED_FILE
    if not path.is_file():
        return []
    try:
        record = json.loads(path.read_text())
        return [{"run": str(r["run"]), "from": str(r["from"])} for r in record]
    except (ValueError, TypeError, KeyError) as e:
        raise RunError(f"{path} is not a list of borrowed runs ({type(e).__name__}: {e}); move it away") from e


def read_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    try:
        rows = json.loads(path.read_text())
        for r in rows:
            _ = (str(r["run"]), int(r["episodes_per_robot"]), int(r["seed"]))
            _ = [float(r[g]["success"]) for g in GROUPS if g in r] or float(r["clean"]["success"])
        return rows
    except (ValueError, TypeError, KeyError) as e:
        raise RunError(f"{path} is not a dose evaluation ({type(e).__name__}: {e}); move it away") from e


def cells(results: Path) -> tuple[dict[int, float], list[Cell]]:
    """(base's clean success by seed, every grid cell) from RESULTS/dose.json."""
    robots = {p.name: config_from_json(p).robots for p in grid_runs(results)}
    base: dict[int, float] = {}
    by_cell: dict[tuple[str, int, float, str | None], dict[int, dict[str, float]]] = {}
    for r in read_rows(results / DOSE_FILE):
        g = parse_run(r["run"])
        if g is None:
            continue
        if g.kind is None:
            if g.control is None:
                base[g.seed] = float(r["clean"]["success"])
            continue
        clean = float(r["clean"]["success"])
        if g.control is None and g.count >= robots.get(r["run"], pert.DEFAULT_ROBOTS):
            clean = math.nan  # no clean robot in training (count 30): the clean condition says nothing of it
        key = (g.kind, g.count, g.magnitude, g.control)
        by_cell.setdefault(key, {})[g.seed] = {"clean": clean, "perturbed": float(r["perturbed"]["success"])}
    out = []
    in_order = sorted(by_cell.items(), key=lambda kv: (*kv[0][:3], kv[0][3] or ""))  # no control first
    for (kind, count, magnitude, control), by_seed in in_order:
        seeds = tuple(sorted(by_seed))
        success = {g: np.array([by_seed[k][g] for k in seeds]) for g in GROUPS}
        out.append(Cell(kind, count, magnitude, seeds, success, control))
    return base, out


def clean_alone(results: Path) -> dict[int, dict[int, float]]:
    """The clean-alone runs' success (study.controls) by their clean robots, then seed, from RESULTS/dose.json."""
    out: dict[int, dict[int, float]] = {}
    for r in read_rows(results / DOSE_FILE):
        g = parse_run(r["run"])
        if g is not None and g.kind is None and g.control == CLEAN_ALONE:
            out.setdefault(g.count, {})[g.seed] = float(r["clean"]["success"])
    return out


_LIMIT_ROW = re.compile(r"^limit-(?P<kind>[A-Z]{2})-m(?P<magnitude>[0-9.]+)$")


def limits(results: Path) -> dict[tuple[str, float], tuple[float, int]]:
    """The scripted limit's (success, episodes) by (kind, magnitude), from RESULTS/dose.json."""
    out = {}
    for r in read_rows(results / DOSE_FILE):
        if (m := _LIMIT_ROW.match(r["run"])) is not None:
            got = r["perturbed"]
            out[(m["kind"], float(m["magnitude"]))] = (float(got["success"]), int(got["episodes"]))
    return out
