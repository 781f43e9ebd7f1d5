"""Step 1 of a dose study (`sweeps.dose evaluate`): every complete grid run's final policy
re-evaluated, and the scripted physical limit at each of the grid's (kind, magnitude); rows to
RESULTS/dose.json after each run, so an interrupted evaluation resumes. With `--unscored N` the runs
whose observation remembers the last episode are scored on another reach (RESULTS/dose-unscored<N>.json)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import jax

from kuka_mjx import envs
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.episodes import run_episodes
from kuka_mjx.envs.reach_config import MEMORY_FIELDS
from kuka_mjx.envs.scripted import limit_controller
from kuka_mjx.runs.config import RunError, TrainConfig, config_from_json
from kuka_mjx.runs.evaluate import evaluate_matrix
from kuka_mjx.runs.rundir import write_atomic
from kuka_mjx.study.dose_grid import GROUPS, borrowed, grid_runs, parse_run, pick, read_rows
from kuka_mjx.study.files import DOSE_FILE, UNSCORED_FILE

MAX_UNSCORED = 10  # --unscored's bound: far past the third reach, where the success settled in a diagnostic chain


def evaluate(
    results: Path,
    episodes: int = 20,
    seed: int = 1000,
    log: Callable[[str], None] = print,
    limit: bool = True,
    unscored: int = 1,
    runs: list[str] | None = None,
) -> Path:
    """Re-evaluate every complete grid run not yet in RESULTS/dose.json (see the module doc) and, with
    `limit`, the scripted physical limit at each of the grid's (kind, magnitude).

    `unscored` (kuka_mjx.envs.episodes): the episodes a robot whose observation remembers the last
    plays before each scored one. Another number than the default 1 evaluates only those runs (the
    others' figures would not change) trained here, not borrowed (their policies stay in their
    report), into RESULTS/dose-unscored<N>.json, and no limit (the scripted controller observes nothing).
    `runs` (name globs) keeps to the complete runs they match, and no limit; RunError if one matches none.
    """
    path = results / (DOSE_FILE if unscored == 1 else UNSCORED_FILE.format(unscored))
    rows = read_rows(path)
    done = {r["run"] for r in rows if r["episodes_per_robot"] == episodes and r["seed"] == seed}
    candidates = grid_runs(results)
    if runs is not None:
        named, unmatched = pick((p.name for p in candidates), runs)
        if unmatched:  # each glob must name something, as borrow's: a typo is not a smaller evaluation
            raise RunError(f"--runs {unmatched[0]}: no complete run of {results} matches")
        keep = set(named)
        candidates = [p for p in candidates if p.name in keep]
        limit = False
    configs = {p: config_from_json(p) for p in candidates if p.name not in done}
    if unscored != 1:
        lent = {name for names in borrowed(results).values() for name in names}
        configs = {p: c for p, c in configs.items() if p.name not in lent and c.env.observation in MEMORY_FIELDS}
        limit = False
    log(f"dose: {len(done)} run(s) evaluated already, {len(configs)} to evaluate ({episodes} episodes per robot)")
    for i, (run, config) in enumerate(configs.items(), 1):
        g = parse_run(run.name)
        assert g is not None  # grid_runs keeps only these
        if g.control is not None:  # each robot's policy under its own error, as trained
            row = _evaluate_control(run, config, episodes, seed, unscored)
        else:
            columns: list[tuple[str, float | None]] = [("base", None)]
            if g.kind is not None:  # every robot under the run's error: the perturbed group's condition
                columns.append((f"{g.kind}{config.robots}", g.magnitude))
            (matrix,) = evaluate_matrix([run], episodes, seed, columns, unscored=unscored)
            row = {"run": run.name, "env_steps": matrix[0]["env_steps"], "episodes_per_robot": episodes, "seed": seed}
            for group, col in zip(GROUPS, matrix):
                row[group] = {k: col["all"][k] for k in ("episodes", "success", "score", "length")}
        if config.env.observation in MEMORY_FIELDS:
            row["unscored"] = unscored  # what the scored reach followed
        rows = [r for r in rows if r["run"] != run.name] + [row]
        write_atomic(path, json.dumps(rows, indent=1) + "\n")
        scores = "  ".join(f"{g} {row[g]['success']:.3f}" for g in GROUPS if g in row)
        log(f"[{i}/{len(configs)}] {run.name}: {scores}")
    if limit:  # every grid run here (`runs` turns the limit off), and the configs read above
        rows = _evaluate_limits(candidates, configs, rows, episodes, seed, log)
        write_atomic(path, json.dumps(rows, indent=1) + "\n")
    return path


def _evaluate_control(run: Path, config: TrainConfig, episodes: int, seed: int, unscored: int) -> dict:
    """A control run on its own robots and errors: a policy per robot (independent) or a team that
    is all perturbed (alone) cannot be moved onto other robots. Episodes per robot are raised so
    its smallest group gets as many episodes as a shared run's (`episodes` x 30)."""
    sizes = [n for n in config.make_scenario().group_sizes.values() if n > 0]
    per_robot = math.ceil(episodes * pert.DEFAULT_ROBOTS / min(sizes))
    (matrix,) = evaluate_matrix([run], per_robot, seed, [None], unscored=unscored)
    row = {"run": run.name, "env_steps": matrix[0]["env_steps"], "episodes_per_robot": episodes, "seed": seed,
           "control_episodes_per_robot": per_robot}  # fmt: skip
    for group in GROUPS:  # a group without robots too (alone's clean, clean-alone's perturbed): 0 episodes, nan
        row[group] = {k: matrix[0][group][k] for k in ("episodes", "success", "score", "length")}
    return row


def _evaluate_limits(
    runs: list[Path],
    configs: dict[Path, TrainConfig],
    rows: list[dict],
    episodes: int,
    seed: int,
    log: Callable[[str], None],
) -> list[dict]:
    """The scripted physical limit (envs/scripted.py) at every (kind, magnitude) of the grid `runs`:
    every robot under the error, `episodes` each, as a row `limit-<kind>-m<magnitude>`. `configs` holds
    the runs' configs read already; another is read from its run."""
    # the grid's own runs: a control's robots are not the fleet's (oversampled's 55 of OF5 at 30), and
    # under per-robot offsets which robots play changes which offsets the limit meets
    perturbed = [(p, g) for p in runs if (g := parse_run(p.name)) is not None and g.kind is not None]
    grid = [(p, g) for p, g in perturbed if g.control is None]
    if perturbed and not grid:
        log("dose: no scripted limit (it plays a grid run's robots, and these are controls alone)")
    todo = {}
    for run, g in grid:
        name = f"limit-{g.kind}-m{pert.magnitude_text(g.magnitude)}"
        if not any(r["run"] == name and r["episodes_per_robot"] == episodes and r["seed"] == seed for r in rows):
            todo.setdefault(name, (run, g.kind, g.magnitude))
    if not todo:
        return rows
    first = next(iter(todo.values()))[0]
    config = configs[first] if first in configs else config_from_json(first)
    env = envs.make(config.task, config.env)
    limit = jax.jit(lambda rng, perts: run_episodes(env, perts, rng, episodes, limit_controller(env)))
    for name, (_, kind, magnitude) in todo.items():
        scenario = pert.scenario(f"{kind}{config.robots}", config.robots, magnitude, offsets=config.offsets)
        out = jax.device_get(limit(jax.random.PRNGKey(seed), scenario.stacked(env.sensor_size)))
        n = config.robots * episodes
        row = {"run": name, "env_steps": 0, "episodes_per_robot": episodes, "seed": seed}
        row["perturbed"] = {"episodes": n, "success": float(out["all_success"]), "score": float(out["all_score"]),
                            "length": float(out["all_length"])}  # fmt: skip
        rows = [r for r in rows if r["run"] != name] + [row]
        log(f"{name}: the scripted limit succeeds {row['perturbed']['success']:.3f}")
    return rows
