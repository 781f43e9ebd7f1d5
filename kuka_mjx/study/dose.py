"""Dose-response: at which magnitude each error kind breaks the shared policy, per group and count.

A grid sweep (`sweeps.run --magnitudes-grid OF:0.00025..0.005x5 --counts 5,15,30 --scenarios base`)
leaves runs named `<kind><count>-m<magnitude>-s<seed>` beside `base-s<seed>`. Two steps read them:

1. `evaluate` re-evaluates every complete run's final policy twice, `episodes` per robot each: on
   30 clean robots (the clean group's condition) and on 30 robots all under the run's error at the
   run's magnitude (the perturbed group's). The shared policy acts on each robot alone, so 30
   robots under the error are 30 draws of the perturbed group's condition, and 20 episodes per
   robot give 600 episodes per group whatever the count (a group of 5 robots at 20 episodes has
   100). One evaluation seed for every run: every run meets the same block poses. The rows go to
   RESULTS/dose.json, written after each run, so an interrupted evaluation resumes.
2. `tables` and `render` turn dose.json into each group's mean success over seeds per (kind, count,
   magnitude) with its interval (stats.MEAN), its seed-paired difference from base (stats.PAIRED:
   seed k starts from the same networks in every run), and the *breaking magnitude*: where the
   group's mean success, interpolated log-linearly between grid magnitudes, first falls more than
   `BREAK_DROP` below base's. Its interval (stats.CROSSING) resamples the seeds, the same resample
   for every magnitude and for base, and reads the crossing again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

from kuka_mjx import cli, envs, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.episodes import run_episodes
from kuka_mjx.envs.scripted import limit_controller
from kuka_mjx.runs.cache import enable_compilation_cache
from kuka_mjx.runs.config import RunError, config_from_json, is_complete
from kuka_mjx.runs.evaluate import evaluate_matrix
from kuka_mjx.runs.rundir import replace_atomic, write_atomic
from kuka_mjx.study import stats
from kuka_mjx.study.controls import CONTROLS
from kuka_mjx.study.plan import RUN_DIR

DOSE_FILE = "dose.json"
BREAK_DROP = 0.05  # a group is broken where its success falls this far below base's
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


def grid_runs(results: Path) -> list[Path]:
    """The complete grid and base runs under `results`, by name."""
    named = [p for p in sorted(results.iterdir()) if parse_run(p.name) is not None]
    return [p for p in named if p.is_dir() and is_complete(p)]


def evaluate(
    results: Path, episodes: int = 20, seed: int = 1000, log: Callable[[str], None] = print, limit: bool = True
) -> Path:
    """Re-evaluate every complete grid run not yet in RESULTS/dose.json (see the module doc) and, with
    `limit`, the scripted physical limit at each of the grid's (kind, magnitude)."""
    path = results / DOSE_FILE
    rows = _read(path)
    done = {r["run"] for r in rows if r["episodes_per_robot"] == episodes and r["seed"] == seed}
    todo = [p for p in grid_runs(results) if p.name not in done]
    log(f"dose: {len(done)} run(s) evaluated already, {len(todo)} to evaluate ({episodes} episodes per robot)")
    for i, run in enumerate(todo, 1):
        g = parse_run(run.name)
        assert g is not None  # grid_runs keeps only these
        if g.control is not None:  # each robot's policy under its own error, as trained
            row = _evaluate_control(run, episodes, seed)
        else:
            columns: list[tuple[str, float | None]] = [("base", None)]
            if g.kind is not None:  # every robot under the run's error: the perturbed group's condition
                columns.append((f"{g.kind}{config_from_json(run).robots}", g.magnitude))
            (matrix,) = evaluate_matrix([run], episodes, seed, columns)
            row = {"run": run.name, "env_steps": matrix[0]["env_steps"], "episodes_per_robot": episodes, "seed": seed}
            for group, col in zip(GROUPS, matrix):
                row[group] = {k: col["all"][k] for k in ("episodes", "success", "score", "length")}
        rows = [r for r in rows if r["run"] != run.name] + [row]
        write_atomic(path, json.dumps(rows, indent=1) + "\n")
        log(f"[{i}/{len(todo)}] {run.name}: " + "  ".join(f"{g} {row[g]['success']:.3f}" for g in GROUPS if g in row))
    if limit:
        rows = _evaluate_limits(results, rows, episodes, seed, log)
        write_atomic(path, json.dumps(rows, indent=1) + "\n")
    return path


def _evaluate_control(run: Path, episodes: int, seed: int) -> dict:
    """A control run on its own robots and errors: a policy per robot (independent) or a team that
    is all perturbed (alone) cannot be moved onto other robots. Episodes per robot are raised so
    its smallest group gets as many episodes as a shared run's (`episodes` x 30)."""
    config = config_from_json(run)
    sizes = [n for n in config.make_scenario().group_sizes.values() if n > 0]
    per_robot = math.ceil(episodes * pert.DEFAULT_ROBOTS / min(sizes))
    (matrix,) = evaluate_matrix([run], per_robot, seed, [None])
    row = {"run": run.name, "env_steps": matrix[0]["env_steps"], "episodes_per_robot": episodes, "seed": seed,
           "control_episodes_per_robot": per_robot}  # fmt: skip
    for group in GROUPS:
        row[group] = {k: matrix[0][group][k] for k in ("episodes", "success", "score", "length")}
    return row


def _evaluate_limits(
    results: Path, rows: list[dict], episodes: int, seed: int, log: Callable[[str], None]
) -> list[dict]:
    """The scripted physical limit (envs/scripted.py) at every (kind, magnitude) of the grid: every
    robot under the error, `episodes` each, as a row `limit-<kind>-m<magnitude>`."""
    grid = [(p, g) for p in grid_runs(results) if (g := parse_run(p.name)) is not None and g.kind is not None]
    todo = {}
    for run, g in grid:
        name = f"limit-{g.kind}-m{pert.magnitude_text(g.magnitude)}"
        if not any(r["run"] == name and r["episodes_per_robot"] == episodes and r["seed"] == seed for r in rows):
            todo.setdefault(name, (run, g.kind, g.magnitude))
    if not todo:
        return rows
    config = config_from_json(next(iter(todo.values()))[0])
    env = envs.make(config.task, config.env)
    limit = jax.jit(lambda rng, perts: run_episodes(env, perts, rng, episodes, limit_controller(env)))
    for name, (_, kind, magnitude) in todo.items():
        scenario = pert.scenario(f"{kind}{config.robots}", config.robots, magnitude)
        out = jax.device_get(limit(jax.random.PRNGKey(seed), scenario.stacked(env.sensor_size)))
        n = config.robots * episodes
        row = {"run": name, "env_steps": 0, "episodes_per_robot": episodes, "seed": seed}
        row["perturbed"] = {"episodes": n, "success": float(out["all_success"]), "score": float(out["all_score"]),
                            "length": float(out["all_length"])}  # fmt: skip
        rows = [r for r in rows if r["run"] != name] + [row]
        log(f"{name}: the scripted limit succeeds {row['perturbed']['success']:.3f}")
    return rows


def _read(path: Path) -> list[dict]:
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
    for r in _read(results / DOSE_FILE):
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
    for (kind, count, magnitude, control), by_seed in sorted(
        by_cell.items(), key=lambda kv: (*kv[0][:3], kv[0][3] or "")
    ):  # noqa: E501
        seeds = tuple(sorted(by_seed))
        success = {g: np.array([by_seed[k][g] for k in seeds]) for g in GROUPS}
        out.append(Cell(kind, count, magnitude, seeds, success, control))
    return base, out


_LIMIT_ROW = re.compile(r"^limit-(?P<kind>[A-Z]{2})-m(?P<magnitude>[0-9.]+)$")


def limits(results: Path) -> dict[tuple[str, float], tuple[float, int]]:
    """The scripted limit's (success, episodes) by (kind, magnitude), from RESULTS/dose.json."""
    out = {}
    for r in _read(results / DOSE_FILE):
        if (m := _LIMIT_ROW.match(r["run"])) is not None:
            got = r["perturbed"]
            out[(m["kind"], float(m["magnitude"]))] = (float(got["success"]), int(got["episodes"]))
    return out


@dataclasses.dataclass(frozen=True)
class Breaking:
    """Where a group's success first falls BREAK_DROP below base's, and its interval (stats.CROSSING).

    -inf: already at the grid's first magnitude; +inf: nowhere on the grid (a bound may be either)."""

    value: float
    low: float
    high: float
    n: int  # seeds
    grid: tuple[float, float]  # the grid's first and last magnitudes

    def text(self, unit: str = "") -> str:
        def f(x: float) -> str:
            if math.isnan(x):
                return "—"
            if x == -math.inf:
                return f"<= {self.grid[0]:.3g}"
            if x == math.inf:
                return f"> {self.grid[1]:.3g}"
            return f"{x:.3g}"

        unit = f" {unit}" if unit else ""
        if math.isnan(self.value):
            return "—"
        return f"{f(self.value)}{unit} [{f(self.low)}, {f(self.high)}]"


def crossing(magnitudes: np.ndarray, drop: np.ndarray) -> float:
    """The first magnitude where `drop` (success minus base's, by magnitude) falls below -BREAK_DROP,
    interpolated in log magnitude; -inf where the first already does, +inf where none does."""
    below = np.nonzero(drop < -BREAK_DROP)[0]
    if len(below) == 0:
        return math.inf
    i = int(below[0])
    if i == 0:
        return -math.inf
    x0, x1 = math.log(magnitudes[i - 1]), math.log(magnitudes[i])
    t = (drop[i - 1] + BREAK_DROP) / (drop[i - 1] - drop[i])
    return float(math.exp(x0 + t * (x1 - x0)))


def breaking(row: Sequence[Cell], group: str, base: dict[int, float], reps: int = stats.REPS) -> Breaking:
    """The breaking magnitude of `group` over one (kind, count)'s cells, seed-paired with base."""
    mags = np.array([c.magnitude for c in row])
    grid = (float(mags[0]), float(mags[-1]))
    seeds = sorted(set(base).intersection(*(set(c.seeds) for c in row)))
    d = np.array([[c.success[group][c.seeds.index(k)] - base[k] for c in row] for k in seeds]).reshape(len(seeds), -1)
    if len(seeds) < 2 or not np.isfinite(d).all():  # too few seeds, or a group without robots
        return Breaking(math.nan, math.nan, math.nan, len(seeds), grid)
    value = crossing(mags, d.mean(0))
    rng = np.random.default_rng(0)
    boot = np.array([crossing(mags, d[rng.integers(0, len(seeds), len(seeds))].mean(0)) for _ in range(reps)])
    level = stats.expanded_level(len(seeds))
    # inverted_cdf: a resample's crossing, never an interpolation between two (which +-inf would make nan)
    low, high = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return Breaking(value, float(low), float(high), len(seeds), grid)


# -- the report ----------------------------------------------------------------------------------


def _rows(found: Sequence[Cell]) -> dict[tuple[str, int], list[Cell]]:
    """The cells by (kind, count), each row in increasing magnitude."""
    out: dict[tuple[str, int], list[Cell]] = {}
    for c in sorted(found, key=lambda c: (c.kind, c.count, c.magnitude)):
        out.setdefault((c.kind, c.count), []).append(c)
    return out


def _unit(kind: str) -> str:
    return pert.KIND_BY_NAME[kind].unit


def render(results: Path, reps: int = stats.REPS, figures: bool = True) -> str:
    """The text of RESULTS/DOSE.md; the phase maps are written beside it unless `figures` is False."""
    base, every = cells(results)
    found = [c for c in every if c.control is None]  # the shared policy's: the maps and breaking magnitudes
    if not found:
        raise RunError(f"{results / DOSE_FILE} holds no grid run (run `python -m sweeps.dose evaluate` first)")
    rows = _rows(found)
    limit = limits(results)
    est = stats.estimates(
        {(c.kind, c.count, c.magnitude, c.control, g): c.success[g] for c in every for g in GROUPS}, reps
    )
    base_est = stats.estimates({"base": np.array([base[k] for k in sorted(base)])}, reps)["base"]["mean"]
    out = [
        f"# Dose-response: {results.name}",
        "",
        f"Each policy re-evaluated on clean robots and on robots all under its error ({DOSE_FILE}). "
        f"Base (clean, {base_est.n} seeds): {base_est.text('.3f')}. Cells: mean success over seeds "
        f"[{stats.MEAN.caption()}] (seeds). Breaking magnitude: where the group's mean success, interpolated "
        f"in log magnitude, first falls {BREAK_DROP} below base's, seed-paired; interval: {stats.CROSSING.caption()}. "
        f"Scripted limit (envs/scripted.py: a controller that knows its error and the true state): success over "
        f"its episodes, every robot under the error; interval: {stats.RATE.caption()}.",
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
    out += _controls_table(every, est, limit)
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
        name = f"{kind}{count} at {m:g} {_unit(kind)}".rstrip()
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


# -- command line (python -m sweeps.dose) ----------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """sweeps.dose; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("sweeps.dose", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="sweeps.dose", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("step", choices=("evaluate", "report"), help="evaluate the grid's runs, or write DOSE.md")
    p.add_argument("results", type=Path, help="a grid sweep's results directory (sweeps.run --magnitudes-grid)")
    p.add_argument("--episodes", type=cli.bounded(1, validate.MAX_EPISODES), default=20,
                   help="evaluate: episodes per robot in each condition (default 20: 600 per group)")  # fmt: skip
    p.add_argument("--seed", type=cli.bounded(0, validate.MAX_SEED), default=1000,
                   help="evaluate: evaluation seed, the block poses drawn (default 1000)")  # fmt: skip
    p.add_argument("--reps", type=cli.bounded(100, 1_000_000), default=stats.REPS,
                   help=f"report: bootstrap resamples per interval (default {stats.REPS})")  # fmt: skip
    args = p.parse_args(argv)
    if not args.results.is_dir():
        p.error(f"{args.results} is not a directory")
    try:
        if args.step == "evaluate":
            enable_compilation_cache()
            evaluate(args.results, args.episodes, args.seed)
        else:
            path = args.results / "DOSE.md"
            write_atomic(path, render(args.results, args.reps) + "\n")
            print(f"wrote {path}")
    except RunError as e:
        p.error(str(e))
    except OSError as e:  # a full disk: the file named
        p.error(f"cannot write {e.filename or args.results} ({e.strerror or e})")
    return 0
