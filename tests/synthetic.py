"""Synthetic study data with known effects (no training): run directories (config.json,
metrics.csv, final.json) and evaluations, shared by the report and claims tests."""

from __future__ import annotations

import csv
import json
import math

import numpy as np

from kuka_mjx import runs as run_io
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study import report

EVALS = 10
REPS = 500  # bootstrap resamples in the report tests (the report's default is stats.REPS)


def write_run(root, scenario, seed, success, score=None, complete=True, magnitudes=None) -> None:
    """A synthetic run directory: config.json, metrics.csv (one row per value of `success`), final.json."""
    config = TrainConfig(scenario=scenario, seed=seed, total_steps=1_000_000, eval_every=100_000)
    run = root / f"{scenario}-s{seed}"
    run.mkdir(parents=True)
    data = run_io.config_to_json(config)
    if magnitudes is not None:  # the field another change adds to TrainConfig
        data["config"]["magnitudes"] = magnitudes
    (run / "config.json").write_text(json.dumps(data))
    success = np.asarray(success, float)
    score = np.asarray(score if score is not None else 2000 * success - 1000, float)
    n_pert = int(config.make_scenario().perturbed_mask.sum())
    rows = []
    for i in range(len(success)):
        row = dict.fromkeys(run_io.METRIC_FIELDS, 0.0)
        row.update(env_steps=(i + 1) * 100_000, updates=i + 1)
        for g in run_io.GROUPS:
            nan = g == "perturbed" and n_pert == 0
            row[f"{g}_score"] = math.nan if nan else score[i]
            row[f"{g}_success"] = math.nan if nan else success[i]
            row[f"{g}_score_std"] = math.nan if nan else 10.0
        rows.append(row)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=run_io.METRIC_FIELDS)
        w.writeheader()
        w.writerows(rows)
    if complete:
        (run / "final.json").write_text(json.dumps(rows[-1]))


def curve(final: float, wobble: float = 0.0, start: float = 0.1) -> np.ndarray:
    """Success from `start` rising to `final` by the 6th evaluation, then +-wobble on alternate evaluations."""
    x = np.minimum(1.0, np.arange(1, EVALS + 1) / 6)
    y = start + (final - start) * x
    y[6:] += wobble * np.tile([-1.0, 1.0], 2)
    return np.clip(y, 0.0, 1.0)


# Each scenario's planted final level (mean over seeds), its spread over seeds, and its wobble
# (instability) over the last evaluations: every claim of the paper true, with large effects
# (half the robots perturbed the worst case of each kind, success falling with the count; a
# wobble lifts the last evaluation, the final, by itself).
PAPER_LIKE = {
    "base": (0.96, 0.02, 0.0),
    "IF5": (0.97, 0.02, 0.0),
    "IF15": (0.88, 0.02, 0.0),
    "IF25": (0.92, 0.02, 0.0),
    "IV5": (0.97, 0.02, 0.0),
    "IV15": (0.80, 0.02, 0.08),
    "IV25": (0.84, 0.02, 0.08),
    "OF5": (0.92, 0.02, 0.0),
    "OF15": (0.84, 0.02, 0.0),
    "OF25": (0.88, 0.02, 0.0),
    "OV5": (0.66, 0.03, 0.08),
    "OV15": (0.56, 0.03, 0.08),
    "OV25": (0.61, 0.03, 0.08),
    "IF15-large": (0.95, 0.02, 0.0),
    "OF15-large": (0.50, 0.05, 0.0),
    "IF25-multi": (0.55, 0.05, 0.0),
    "OF25-multi": (0.40, 0.05, 0.0),
}


def write_study(root, levels, seeds=range(10), rng_seed=0) -> None:
    """Synthetic runs, and an initial.json of their step-0 policies (scores near -1000, success 0)."""
    rng, rng_initial = np.random.default_rng(rng_seed), np.random.default_rng(rng_seed + 1)
    initial = []
    for scenario, (level, spread, wobble) in levels.items():
        for k in seeds:
            final = float(np.clip(rng.normal(level, spread), 0.0, 1.0 - wobble))
            write_run(root, scenario, k, curve(final, wobble, start=rng.uniform(0.0, 0.3)))
            initial.append(evaluation(f"{scenario}-s{k}", 0, dict.fromkeys(run_io.GROUPS, 0.0)))
            for g in run_io.GROUPS:
                initial[-1][g]["score"] = float(rng_initial.normal(-1000, 50))
    (root / report.INITIAL).write_text(json.dumps(initial))


def evaluation(run: str, steps: int, success: dict[str, float]) -> dict:
    """A row as kuka_mjx.evaluate --json writes it (20 episodes per robot, 30 robots)."""
    row = {"run": f"results/{run}", "env_steps": steps, "episodes_per_robot": 20}
    for g, p in success.items():
        n = 0 if math.isnan(p) else 600 if g == "all" or math.isnan(success["perturbed"]) else 300
        row[g] = {"episodes": n, "success": p, "success_se": 0.0, "score": 100.0 * p, "length": 1.0}
    return row
