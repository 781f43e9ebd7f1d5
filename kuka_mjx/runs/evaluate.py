"""Re-evaluate trained runs on many fresh episodes, each group under its own perturbations.

  python -m kuka_mjx.evaluate RUN_DIR [RUN_DIR ...] --episodes 20 [--seed 1000] [--json out.json]
  python -m kuka_mjx.evaluate RUN_DIR --under OF30 --magnitude 0.01   # every robot under OF, 1 cm

A run's own evaluations use `eval_episodes` (default 2) episodes per robot, 60 in all: a
success rate from 60 episodes carries a standard error of up to ±0.065. This tool restores
each run's newest checkpoint (verified against its digest, as `--resume` does) and runs the
same deterministic evaluation as training (`PPO.evaluate`) with `--episodes` per robot and
an evaluation seed of its own, then prints success, score and length for all robots and the
clean and perturbed groups, with the success rate's 95 % Wilson interval. `--under` swaps
each run's perturbations for another scenario's (the transfer question: does a policy
trained under A work under B?). `--initial` evaluates each run's *initial* networks instead
(step 0, rebuilt from its seed exactly as training starts; no checkpoint is read): the
runs' starting conditions, which claim C11 ranks seeds by (sweeps.report reads
RESULTS_DIR/initial.json). Nothing in the run directory is written.

Bad input (a missing run, no or a corrupt checkpoint, runs of different configurations,
episodes < 1, an unknown --under scenario, an unwritable or existing --json) is a one-line
error with exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
from scipy import stats

from kuka_mjx import cli, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.envs.reach import OBS_SIZE
from kuka_mjx.runs import GROUPS, RunError
from kuka_mjx.runs.config import TrainConfig, make_algo
from kuka_mjx.runs.rundir import check_writable_file, write_atomic


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = cli.Parser(
        prog="python -m kuka_mjx.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run directories written by train.py")
    p.add_argument(
        "--episodes",
        type=cli.bounded(1, validate.MAX_EPISODES),
        default=20,
        help="deterministic episodes per robot (default 20)",
    )
    p.add_argument(
        "--seed",
        type=cli.bounded(0, validate.MAX_SEED),
        default=1000,
        help="evaluation seed: the block poses drawn (default 1000)",
    )
    p.add_argument(
        "--under",
        metavar="SCENARIO",
        help="evaluate under this scenario's perturbations instead of each run's own (e.g. IF30: every robot IF)",
    )
    p.add_argument("--magnitude", type=cli.magnitude, help="the --under scenario's magnitude in metres")
    p.add_argument(
        "--initial",
        action="store_true",
        help="evaluate each run's initial networks (step 0, from its seed) instead of its newest checkpoint",
    )
    p.add_argument("--json", type=Path, help="also write the results to this new file")
    p.add_argument("--force", action="store_true", help="let --json replace an existing file")
    return p.parse_args(argv)


@functools.lru_cache(maxsize=4)
def _evaluator(static: TrainConfig) -> tuple[Any, Callable, Callable]:
    """The algorithm of `static` (a static key, episodes included), its jitted evaluation and
    init: traced and compiled once per process, not once per call (transfer, tests, the fuzz)."""
    algo = make_algo(static)
    return algo, jax.jit(algo.evaluate, static_argnames="unscored"), jax.jit(algo.init)


def evaluate_runs(
    run_dirs: list[Path],
    episodes: int,
    seed: int,
    under: str | None = None,
    under_magnitude: float | None = None,
    initial: bool = False,
) -> list[dict[str, Any]]:
    """Evaluate each run's newest checkpoint (or, with `initial`, its step-0 networks); one dict
    of group metrics per run.

    `under` (a scenario name, with `under_magnitude`) evaluates every policy with its robots
    under that scenario's perturbations instead of the ones it trained with: `IF30` on a
    30-robot run puts every robot under IF, i.e. 30 new robots with an error unseen or seen.
    """
    column = None if under is None else (under, under_magnitude)
    return [rows[0] for rows in evaluate_matrix(run_dirs, episodes, seed, [column], initial=initial)]


def evaluate_matrix(
    run_dirs: list[Path],
    episodes: int,
    seed: int,
    columns: list[tuple[str, float | None] | None],
    done: Callable[[Path, list[dict[str, Any]]], None] | None = None,
    initial: bool = False,
    unscored: int = 1,
) -> list[list[dict[str, Any]]]:
    """Each run under each column's (scenario, magnitude), None being the run's own; one
    compiled evaluation serves them all. `done(run_dir, rows)` is called after each run.
    `initial`: the runs' step-0 networks (rebuilt from each seed), not their checkpoints.
    `unscored`: the episodes an observation that remembers the last plays before each scored one
    (kuka_mjx.envs.episodes; one by default, as in training's own evaluations)."""
    configs = [run_io.load_config(d) if initial else run_io.load_resumable(d) for d in run_dirs]
    statics = {dataclasses.replace(c, eval_episodes=episodes).static_key() for c in configs}
    if len(statics) != 1:
        raise RunError("runs evaluated together must share one configuration (all but scenario and seed)")
    targets = []
    for column in columns:
        try:
            targets.append(None if column is None else pert.scenario(column[0], configs[0].robots, column[1]))
        except ValueError as e:
            raise RunError(f"--under: {e}") from e
    algo, evaluate, init = _evaluator(statics.pop())
    results = []
    for run_dir, config in zip(run_dirs, configs):
        if initial:  # the state training starts from: the same key and perturbations as runs.loop
            ts = init(jax.random.PRNGKey(config.seed), config.make_scenario().stacked(algo.env.sensor_size))
        else:
            ts = run_io.restore_latest(run_dir, algo, config)
        rows = []
        for column, target in zip(columns, targets):
            scenario = config.make_scenario() if target is None else target
            out = jax.device_get(evaluate(ts, jax.random.PRNGKey(seed), scenario.stacked(OBS_SIZE), unscored=unscored))
            row: dict[str, Any] = {"run": str(run_dir), "env_steps": int(ts.env_steps), "episodes_per_robot": episodes}
            if column is not None:
                row["under"] = {"scenario": column[0], "magnitude": column[1]}
            rows.append(row | _groups(out, scenario, episodes))
        if done is not None:
            done(run_dir, rows)
        results.append(rows)
    return results


def _groups(out: dict[str, Any], scenario: pert.Scenario, episodes: int) -> dict[str, Any]:
    sizes = scenario.group_sizes
    groups = {}
    for g in GROUPS:
        n = sizes[g] * episodes
        p = float(out[f"{g}_success"])  # nan for a group without robots
        groups[g] = {
            "episodes": n,
            "success": p,
            "success_se": math.sqrt(p * (1 - p) / n) if n else float("nan"),
            "success_ci95": wilson(p, n),
            "score": float(out[f"{g}_score"]),
            "length": float(out[f"{g}_length"]),
        }
    return groups


def wilson(p: float, n: int) -> list[float]:
    """95 % Wilson interval of a success rate p over n episodes (nan for n = 0).

    Unlike p ± 1.96 sqrt(p(1-p)/n) it does not shrink to a point at p = 0 or 1.
    """
    if not n or not math.isfinite(p):
        return [float("nan"), float("nan")]
    ci = stats.binomtest(round(p * n), n).proportion_ci(confidence_level=0.95, method="wilson")
    return [float(ci.low), float(ci.high)]


def format_row(row: dict[str, Any]) -> str:
    def group(g: str) -> str:
        r = row[g]
        if not r["episodes"]:
            return f"{g} -"
        lo, hi = r["success_ci95"]
        return f"{g} {r['success']:.3f} [{lo:.3f}, {hi:.3f}] (n={r['episodes']}, score {r['score']:.0f})"

    return f"{row['run']}  @{row['env_steps']:,} steps  " + "  ".join(group(g) for g in GROUPS)


def main(argv: list[str] | None = None) -> int:
    """python -m kuka_mjx.evaluate; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("python -m kuka_mjx.evaluate", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    try:
        if args.magnitude is not None and args.under is None:
            raise RunError("--magnitude is the --under scenario's; pass --under SCENARIO with it")
        if args.episodes < 1:
            raise RunError(f"--episodes must be >= 1, got {args.episodes}")
        for d in args.runs:
            if not d.is_dir():
                raise RunError(f"{d} is not a directory")
        if args.json is not None:  # checked before the evaluation's work, not after it
            check_writable_file(args.json, "--json", overwrite=args.force)
        results = evaluate_runs(args.runs, args.episodes, args.seed, args.under, args.magnitude, args.initial)
    except RunError as e:
        print(f"python -m kuka_mjx.evaluate: error: {e}", file=sys.stderr)
        return 2
    for row in results:
        print(format_row(row))
    if args.json is not None:
        try:
            write_atomic(args.json, json.dumps(results, indent=2) + "\n")
        except OSError as e:  # a full disk: the results are printed above
            message = f"cannot write --json {args.json} ({e.strerror})"
            print(f"python -m kuka_mjx.evaluate: error: {message}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
