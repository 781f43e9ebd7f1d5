"""A sweep's plan: which (scenario, magnitude, control, seed) runs it holds, under which names, and
how they batch into compiled programs.

A run directory is named `<scenario>[-m<magnitude>][-<control>]-s<seed>` (RUN_DIR): the name is the
report's summary key and the seed. Runs batch together when they share everything but scenario,
magnitude and seed (TrainConfig.static_key): those are data on the program's leading run axis.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx import validate
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study.controls import CONTROLS, ControlError, control_config, control_run_name
from kuka_mjx.study.files import REPORT_FILES
from kuka_mjx.study.results import scenario_key

# `<scenario>[-m<magnitude>]-s<seed>`: '+' joins terms (IF5+EF5); -m names a grid run's magnitude
RUN_DIR = re.compile(
    r"^(?P<scenario>[A-Za-z0-9+-]+?)(?:-m(?P<magnitude>[0-9]+(?:\.[0-9]+)?))?"
    rf"(?:-(?P<control>{'|'.join(sorted(CONTROLS, key=len, reverse=True))}))?-s(?P<seed>[0-9]+)$"
)
BACKENDS = ("local", "processes", "ray")
# 10,000 seeds per sweep: 3,000x the paper's 3; each is a run directory planned up front.
MAX_SEEDS = 10_000
# CPUs Ray reserves per group: more cores than any one node has.
MAX_CPUS_PER_TASK = 4096

Log = Callable[[str], None]


class SweepError(Exception):
    """Bad sweep input or a results directory that cannot be used as asked."""


class GroupFailed(Exception):
    """Some groups of a sweep failed to train (the others' results are kept)."""


# -- input --------------------------------------------------------------------------------


def parse_seeds(spec: str) -> list[int]:
    """'0-2' -> [0, 1, 2]; '0,3,5' -> [0, 3, 5]; items may mix ('0-2,7'); duplicates dropped."""
    seeds: list[int] = []
    for item in spec.split(","):
        # ASCII digits only (\d also matches Unicode digits); at most 10 digits, as MAX_SEED has.
        m = re.fullmatch(r" *([0-9]{1,10}) *(?:- *([0-9]{1,10}) *)?", item, re.ASCII)
        if not m:
            raise SweepError(f"bad --seeds {spec!r}: expected e.g. '0-2' or '0,3,5' (non-negative integers)")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise SweepError(f"bad --seeds {spec!r}: range {lo}-{hi} is empty")
        if hi > validate.MAX_SEED:
            raise SweepError(f"bad --seeds {spec!r}: seeds must be <= {validate.MAX_SEED} (JAX keeps 32 bits)")
        if hi - lo >= MAX_SEEDS or len(seeds) + hi - lo >= MAX_SEEDS:
            raise SweepError(f"bad --seeds {spec!r}: more than {MAX_SEEDS:,} seeds")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def parse_scenarios(spec: str, robots: int) -> list[str]:
    """'all' -> the paper's 17 scenarios; else a comma list, each checked against `robots`."""
    # Only spaces around commas are forgiven: a newline or tab would end up in a directory name.
    names = list(pert.SCENARIO_NAMES) if spec.strip(" ") == "all" else [s.strip(" ") for s in spec.split(",")]
    if not all(names):
        raise SweepError(f"bad --scenarios {spec!r}: empty name")
    for name in names:
        try:
            pert.scenario(name, robots)
        except ValueError as e:
            raise SweepError(str(e)) from None
    return list(dict.fromkeys(names))


def parse_counts(spec: str, robots: int) -> list[int]:
    """'5,15,30' -> [5, 15, 30]: perturbed robots, each 1..robots."""
    try:
        counts = [int(c) for c in spec.split(",")]
    except ValueError:
        raise SweepError(f"bad --counts {spec!r}: expected e.g. '5,15,30'") from None
    if not counts or not all(1 <= c <= robots for c in counts):
        raise SweepError(f"bad --counts {spec!r}: each count must be in [1, {robots}] (--robots {robots})")
    return list(dict.fromkeys(counts))


@dataclasses.dataclass(frozen=True)
class Run:
    """One run of a sweep: its config and its directory."""

    config: TrainConfig
    path: Path

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def env_steps(self) -> int:
        return self.config.num_updates * self.config.steps_per_update


def run_name(config: TrainConfig) -> str:
    """`<scenario>-s<seed>`, or `<scenario>-m<magnitude>-s<seed>` for a run of a set magnitude: the
    report's summary key (what it pools seeds over) and the seed. A control run's name adds its
    control before the seed (study.controls.control_run_name)."""
    return f"{scenario_key(config)}-s{config.seed}"


def plan(
    base: TrainConfig,
    scenarios: Sequence[str | tuple[str, float | None]],
    seeds: Sequence[int],
    out: Path,
    controls: Sequence[str] = (),
    controls_only: bool = False,
) -> list[Run]:
    """Every (scenario, seed) run of the sweep, scenario-major; a scenario may be (name, magnitude).
    Each of `controls` adds its run of every run it applies to (study.controls), after all the
    shared runs: alone skips runs with no clean or no perturbed robot. `controls_only` keeps the
    control runs alone (their shared runs' reference trained elsewhere, e.g. at another budget)."""
    runs = []
    for s in scenarios:
        name, magnitude = (s, base.magnitude) if isinstance(s, str) else s
        for k in seeds:
            config = dataclasses.replace(base, scenario=name, magnitude=magnitude, seed=k)
            runs.append(Run(config, out / run_name(config)))
    shared = list(runs)
    planned = {r.path for r in runs}
    for control in controls:
        for r in shared:
            try:
                config = control_config(r.config, control)
            except ControlError:
                continue
            path = out / control_run_name(config, control, r.name)  # named after the run it controls
            if path not in planned:  # clean-alone: one run serves every cell of a count
                planned.add(path)
                runs.append(Run(config, path))
    return runs[len(shared) :] if controls_only else runs


def parse_controls(spec: str | None) -> list[str]:
    """`--controls alone,independent` (study.controls.CONTROLS)."""
    names = [] if spec is None else [c.strip() for c in spec.split(",")]
    bad = [c for c in names if c not in CONTROLS]
    if bad or (spec is not None and not names):
        raise SweepError(f"bad --controls {spec!r}: expected a comma list of {', '.join(CONTROLS)}")
    return list(dict.fromkeys(names))


GRID_COUNTS = (5, 15, 30)  # perturbed robots per grid scenario: a minority, half, all (of 30)


def parse_grid(spec: str, counts: Sequence[int], robots: int) -> list[tuple[str, float]]:
    """`--magnitudes-grid`: 'OF:0.00025..0.005x5' is 5 magnitudes spaced geometrically from 0.25 mm to
    5 mm (both included); 'OF:0.001,0.002' lists them; several kinds join by ';'. Each kind's
    magnitudes go with each count: (f'{kind}{count}', magnitude), kind-major, then count, then magnitude."""
    out: list[tuple[str, float]] = []
    for item in spec.split(";"):
        kind, sep, values = item.strip(" ").partition(":")
        if not sep or kind not in pert.KINDS:
            raise SweepError(
                f"bad --magnitudes-grid {item!r}: expected KIND:LO..HIxN or KIND:M1,M2 with KIND one of "
                f"{', '.join(pert.KINDS)}"
            )
        magnitudes = _grid_values(item, values)
        for n in counts:
            name = f"{kind}{n}"
            for m in magnitudes:
                try:
                    pert.scenario(name, robots, m)
                except ValueError as e:
                    raise SweepError(f"bad --magnitudes-grid {item!r}: {e}") from None
                out.append((name, m))
    if len(set(out)) < len(out):
        raise SweepError(f"bad --magnitudes-grid {spec!r}: a (kind, count, magnitude) repeats")
    return out


def _grid_values(item: str, values: str) -> list[float]:
    m = re.fullmatch(r" *([0-9.e+-]+) *\.\. *([0-9.e+-]+) *x *([0-9]{1,3}) *", values, re.ASCII)
    try:
        if m:
            lo, hi, n = float(m.group(1)), float(m.group(2)), int(m.group(3))
            if not (0 < lo < hi and math.isfinite(hi) and 2 <= n <= 100):
                raise ValueError("LO..HIxN needs 0 < LO < HI and 2 <= N <= 100")
            # 4 significant digits: names stay short, and the same spec always gives the same runs
            return [float(f"{v:.4g}") for v in np.geomspace(lo, hi, n)]
        listed = [float(v) for v in values.split(",")]
        if not listed or not all(math.isfinite(v) and v >= 0 for v in listed):
            raise ValueError("magnitudes must be finite and >= 0")
        return listed
    except ValueError as e:
        raise SweepError(f"bad --magnitudes-grid {item!r}: {e}") from None


def check_out_dir(out: Path) -> None:
    """An existing --out is reused only if it holds nothing but run directories and a report."""
    if not out.exists():
        return
    if not out.is_dir():
        raise SweepError(f"--out {out} exists and is not a directory")
    for entry in sorted(out.iterdir()):
        if entry.is_dir() and RUN_DIR.match(entry.name):
            continue
        if entry.is_file() and REPORT_FILES.match(entry.name):
            continue
        raise SweepError(f"--out {out} is not a sweep directory (it contains {entry.name!r}); choose another --out")


def split_complete(runs: Sequence[Run]) -> tuple[list[Run], list[Run]]:
    """(complete, to train). A complete run must have been trained with the planned config."""
    done, todo = [], []
    for r in runs:
        if not run_io.is_complete(r.path):
            todo.append(r)
            continue
        try:
            saved = run_io.config_from_json(r.path)
        except (OSError, ValueError, TypeError, KeyError) as e:
            raise SweepError(f"{r.path} is complete but its config.json is unreadable: {e}") from e
        if saved != r.config:
            asked = r.config.flat()
            diff = ", ".join(f"{k} {v!r} (asked {asked[k]!r})" for k, v in saved.flat().items() if v != asked[k])
            raise SweepError(f"{r.path} was trained with a different config: {diff}; use another --out")
        done.append(r)
    return done, todo


@dataclasses.dataclass(frozen=True)
class Group:
    """Runs trained as one compiled program; `resume_updates`: the checkpoint (in updates) every
    one of them continues from, or None for a fresh start."""

    runs: list[Run]
    resume_updates: int | None = None

    @property
    def env_steps_left(self) -> int:
        return sum(r.env_steps - (self.resume_updates or 0) * r.config.steps_per_update for r in self.runs)


def make_groups(runs: Sequence[Run], batch: int | None) -> list[list[Run]]:
    """Chunks of at most `batch` runs (None: all) of one static config each (one compiled program
    per chunk), in the order the runs come; runs of another static config start a new chunk."""
    by_key: dict[TrainConfig, list[Run]] = {}
    for r in runs:
        by_key.setdefault(r.config.static_key(), []).append(r)
    groups = []
    for same in by_key.values():
        size = len(same) if batch is None else batch
        groups += [list(same[i : i + size]) for i in range(0, len(same), max(size, 1))]
    return groups
