"""A sweep's results read back: its runs (config.json, metrics.csv), their re-evaluations
(evaluations.json) and step-0 evaluations (initial.json), per-scenario summaries over seeds, and
the study's interval estimates. What the report (study/report.py), the claims (study/claims.py)
and the figures (study/figures.py) read; it imports none of them."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study import stats
from kuka_mjx.study.controls import control_of
from kuka_mjx.study.files import EVALUATIONS, INITIAL

GROUPS = ("all", "clean", "perturbed")

FIG2_ROWS = ("IF", "IV", "OF", "OV")
FIG2_COUNTS = (5, 15, 25)
FIG2 = ("base",) + tuple(f"{k}{n}" for k in FIG2_ROWS for n in FIG2_COUNTS)
FIG3 = ("IF15-large", "OF15-large", "OF25-multi", "IF25-multi")  # the paper's panel order (a)-(d)


# -- loading --------------------------------------------------------------------------------


@dataclasses.dataclass
class RunData:
    """One run's config and learning curves (one entry per evaluation; none if read from evaluations)."""

    name: str
    config: TrainConfig
    complete: bool
    metrics: dict[str, np.ndarray]
    magnitudes: str = "paper"  # the magnitude set (TrainConfig.magnitudes; "paper" before it existed)
    recorded: bool = True  # False: known only from evaluations.json (no config.json, no curves)
    initial: dict | None = None  # its step-0 networks' evaluation (initial.json), where there is one

    @property
    def steps(self) -> np.ndarray:
        return self.metrics.get("env_steps", np.array([]))

    @property
    def has_curves(self) -> bool:
        return len(self.steps) > 0


class ReportError(Exception):
    """A results directory whose files cannot be read as asked."""


def _magnitudes(run_dir: Path, config: TrainConfig) -> str:
    """The run's magnitude set: TrainConfig.magnitudes where it exists, else config.json's, else "paper"."""
    try:
        return str(config.get("magnitudes"))
    except KeyError:
        pass
    raw = json.loads((run_dir / "config.json").read_text()).get("config", {})
    for part in (raw, raw.get("env") or {}, raw.get("ppo") or {}):
        if isinstance(part, dict) and "magnitudes" in part:
            return str(part["magnitudes"])
    return "paper"


def set_matters(config: TrainConfig) -> bool:
    """Whether the run's magnitude set changes its scenario (an unbuildable one counts as changed)."""
    try:
        return pert.differs_between_sets(config.scenario, config.robots, config.magnitude)
    except ValueError:
        return True


def load_runs(results: Path) -> list[RunData]:
    """Every run directory under `results` (any directory with config.json and metrics.csv), each
    with its step-0 evaluation where `results`/initial.json has one."""
    runs = []
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        if not ((d / "config.json").is_file() and (d / "metrics.csv").is_file()):
            continue
        try:  # the report reads the evaluations; older files lack later training fields (the losses)
            with open(d / "metrics.csv", newline="") as f:
                text = f.read()
            if not run_io.is_complete(d) and not text.endswith("\n"):
                # a row cut off mid-append (a kill) in a run still training: dropped, as a resume drops it
                text = text[: text.rfind("\n") + 1]
            rows = list(csv.DictReader(io.StringIO(text, newline="")))
            metrics = {k: np.array([float(r[k]) for r in rows]) for k in ("env_steps", *run_io.EVAL_FIELDS)}
        except (OSError, csv.Error, KeyError, TypeError, ValueError) as e:  # ValueError: bad UTF-8 too
            raise ReportError(f"{d / 'metrics.csv'}: unreadable ({type(e).__name__}: {e})") from e
        try:
            config = run_io.config_from_json(d)
        except (OSError, KeyError, TypeError, ValueError) as e:
            raise ReportError(f"{d / 'config.json'} is corrupt ({type(e).__name__}: {e})") from e
        # complete: final.json, or (a run copied without it, as under docs/) curves that reach the budget
        steps = metrics["env_steps"]
        if run_io.is_complete(d) and len(steps) == 0:
            raise ReportError(f"{d / 'metrics.csv'} has no rows, but the run is complete (final.json)")
        complete = run_io.is_complete(d) or (len(steps) > 0 and steps[-1] >= config.total_steps)
        runs.append(RunData(d.name, config, complete, metrics, _magnitudes(d, config)))
    attach_initial(results, runs)
    return runs


def _read_evaluations(results: Path, name: str = EVALUATIONS) -> list[dict]:
    path = results / name
    if not path.is_file():
        return []
    try:
        rows = json.loads(path.read_text())
        for r in rows:  # the fields every row must have, of the right types
            _ = [str(r["run"]), int(r["env_steps"])] + [(float(r[g]["success"]), int(r[g]["episodes"])) for g in GROUPS]
        return rows
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise ReportError(f"{path} is not kuka_mjx.evaluate --json output ({type(e).__name__}: {e})") from e


def load_evaluations(results: Path, runs: Sequence[RunData]) -> dict[str, dict]:
    """`kuka_mjx.evaluate` rows by run name, for the runs whose final checkpoint they evaluated.

    A row of another step count (the run was resumed or retrained since) is left out.
    """
    by_name = {Path(r["run"]).name: r for r in _read_evaluations(results)}
    final = {r.name: int(r.steps[-1]) for r in runs if r.complete and r.has_curves}
    final |= {r.name: int(by_name[r.name]["env_steps"]) for r in runs if not r.recorded and r.name in by_name}
    return {n: r for n, r in by_name.items() if final.get(n) == int(r["env_steps"])}


def attach_initial(results: Path, runs: Sequence[RunData]) -> None:
    """Give each run its step-0 evaluation from initial.json (rows of `kuka_mjx.evaluate --initial`)."""
    rows = {Path(r["run"]).name: r for r in _read_evaluations(results, INITIAL)}
    for name, row in rows.items():
        if int(row["env_steps"]) != 0:
            raise ReportError(f"{results / INITIAL}: row {name} is at {int(row['env_steps']):,} steps, not 0 "
                              "(written by kuka_mjx.evaluate without --initial?)")  # fmt: skip
    for r in runs:
        r.initial = rows.get(r.name)


def runs_from_evaluations(results: Path) -> list[RunData]:
    """Runs known only from evaluations.json, named `<scenario>-s<seed>` (others are skipped)."""
    runs = []
    for row in _read_evaluations(results):
        name = Path(row["run"]).name
        scenario, sep, seed = name.rpartition("-s")
        if not sep or not seed.isdigit():
            continue
        try:
            config = TrainConfig.of(scenario=scenario, seed=int(seed))
            config.make_scenario()
        except (ValueError, TypeError):
            continue
        runs.append(RunData(name, config, True, {}, "paper", recorded=False))
    return runs


# -- per-scenario summary -------------------------------------------------------------------


@dataclasses.dataclass
class Final:
    """One seed's final measurement, per group: success, score, episodes, and where it came from."""

    success: dict[str, float]
    score: dict[str, float]
    episodes: dict[str, int]
    source: str  # "re-evaluated" or "training"


def _final_from_training(run: RunData) -> Final:
    sizes = run_io.group_sizes(run.config)
    return Final(
        success={g: float(run.metrics[f"{g}_success"][-1]) for g in GROUPS},
        score={g: float(run.metrics[f"{g}_score"][-1]) for g in GROUPS},
        episodes={g: sizes[g] * run.config.eval_episodes for g in GROUPS},
        source="training",
    )


def _final_from_evaluation(row: dict) -> Final:
    return Final(
        success={g: float(row[g]["success"]) for g in GROUPS},
        score={g: float(row[g].get("score", math.nan)) for g in GROUPS},
        episodes={g: int(row[g]["episodes"]) for g in GROUPS},
        source="re-evaluated",
    )


@dataclasses.dataclass
class Summary:
    """One scenario over its complete seeds; every per-seed array is indexed like `seeds`."""

    scenario: str
    runs: list[RunData]
    finals: list[Final]

    @property
    def seeds(self) -> list[int]:
        return [r.config.seed for r in self.runs]

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def source(self) -> str:
        return self.finals[0].source if self.finals else "—"

    @property
    def has_curves(self) -> bool:
        return all(r.has_curves for r in self.runs)

    def success(self, group: str = "all") -> np.ndarray:
        return np.array([f.success[group] for f in self.finals])

    def score(self, group: str = "all") -> np.ndarray:
        return np.array([f.score[group] for f in self.finals])

    @property
    def steps_to_90(self) -> list[int | None]:
        out = []
        for r in self.runs:
            hit = np.nonzero(r.metrics["all_success"] >= 0.9)[0] if r.has_curves else []
            out.append(int(r.steps[hit[0]]) if len(hit) else None)
        return out


def paper_order(names: set[str]) -> list[str]:
    return [s for s in FIG2 + FIG3 if s in names] + sorted(s for s in names if s not in FIG2 + FIG3)


def scenario_key(config: TrainConfig) -> str:
    """What a summary pools seeds over: the scenario, and its magnitude where the run sets one
    (a dose-response grid's `OF5-m0.001`), so runs of different magnitudes never mix."""
    if config.magnitude is None:
        return config.scenario
    return f"{config.scenario}-m{pert.magnitude_text(config.magnitude)}"


def run_key(run: RunData) -> str:
    """What a summary pools `run` into: its scenario_key, with the control it was planned as
    (study.controls: `OF5-m0.005-alone`), so a control never pools with the run it controls."""
    control = control_of(run.name, run.config.seed)
    return scenario_key(run.config) + (f"-{control}" if control else "")


def summarize(runs: Sequence[RunData], evals: dict[str, dict] | None = None) -> dict[str, Summary]:
    """Complete runs grouped by scenario (paper order first, then the rest by name).

    A scenario's finals are its re-evaluations when `evals` has every one of its runs, else
    its runs' last training evaluations.
    """
    evals = evals or {}
    by_scenario: dict[str, list[RunData]] = {}
    for r in runs:
        if r.complete and (r.has_curves or r.name in evals):
            by_scenario.setdefault(run_key(r), []).append(r)
    out = {}
    for s in paper_order(set(by_scenario)):
        rs = sorted(by_scenario[s], key=lambda r: r.config.seed)
        if all(r.name in evals for r in rs):
            finals = [_final_from_evaluation(evals[r.name]) for r in rs]
        elif all(r.has_curves for r in rs):
            finals = [_final_from_training(r) for r in rs]
        else:  # known only from evaluations, some of them stale: keep the ones we can read
            rs = [r for r in rs if r.has_curves or r.name in evals]
            finals = [_final_from_evaluation(evals[r.name]) for r in rs]
        out[s] = Summary(s, rs, finals)
    return out


# -- the study's estimates ------------------------------------------------------------------


@dataclasses.dataclass
class Study:
    """The summaries and every scenario's interval estimates, by (scenario, group, metric)."""

    sums: dict[str, Summary]
    est: dict[tuple[str, str, str], dict[str, stats.Estimate]]
    reps: int

    @classmethod
    def of(cls, sums: dict[str, Summary], reps: int = stats.REPS) -> Study:
        samples = {(s, g, m): getattr(x, m)(g) for s, x in sums.items() for g in GROUPS for m in ("success", "score")}
        return cls(sums, stats.estimates(samples, reps=reps), reps)

    def final(self, name: str, group: str = "all") -> stats.Estimate:
        return self.est[(name, group, "success")]["mean"]

    def compare(self, a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> stats.Difference:
        return stats.compare(a, b, reps=self.reps)
