"""A dose-response grid's runs: what their names say (GridRun), the cells they fill, and the
evaluations file (dose.json) both `sweeps.dose` steps share."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx.runs.config import RunError, is_complete
from kuka_mjx.study.plan import RUN_DIR

DOSE_FILE = "dose.json"
GROUPS = ("clean", "perturbed")
_KIND_COUNT = re.compile(r"^(?P<kind>[A-Z]{2})(?P<count>[0-9]+)$")


@dataclasses.dataclass(frozen=True)
class GridRun:
    """What a grid sweep's run directory name says: base (kind None) or a grid cell, maybe a control."""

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
    """The complete grid and base runs under `results`, by name."""
    named = [p for p in sorted(results.iterdir()) if parse_run(p.name) is not None]
    return [p for p in named if p.is_dir() and is_complete(p)]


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
