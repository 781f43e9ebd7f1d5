"""Re-evaluate trained runs on many fresh episodes, each group under its own perturbations.

  python -m kuka_mjx.evaluate RUN_DIR [RUN_DIR ...] --episodes 20 [--seed 1000] [--json out.json]

A run's own evaluations use `eval_episodes` (default 2) episodes per robot, 60 in all: a
success rate from 60 episodes carries a standard error of up to ±0.065. This tool restores
each run's newest checkpoint (verified against its digest, as `--resume` does) and runs the
same deterministic evaluation as training (`PPO.evaluate`) with `--episodes` per robot and
an evaluation seed of its own, then prints success, score and length for all robots and the
clean and perturbed groups, with the success rate's binomial standard error. Nothing in the
run directory is written.

Bad input (a missing run, no or a corrupt checkpoint, runs of different configurations,
episodes < 1, an unwritable --json) is a one-line error with exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import jax

from kuka_mjx import cli, validate
from kuka_mjx import runs as run_io
from kuka_mjx.runs import GROUPS, RunError
from kuka_mjx.runs.config import make_algo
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
    p.add_argument("--json", type=Path, help="also write the results to this new file")
    p.add_argument("--force", action="store_true", help="let --json replace an existing file")
    return p.parse_args(argv)


def evaluate_runs(run_dirs: list[Path], episodes: int, seed: int) -> list[dict[str, Any]]:
    """Evaluate each run's newest checkpoint; one dict of group metrics per run."""
    configs = [run_io.load_resumable(d) for d in run_dirs]
    statics = {dataclasses.replace(c, eval_episodes=episodes).static_key() for c in configs}
    if len(statics) != 1:
        raise RunError("runs evaluated together must share one configuration (all but scenario and seed)")
    algo = make_algo(dataclasses.replace(configs[0], eval_episodes=episodes))
    evaluate = jax.jit(algo.evaluate)
    results = []
    for run_dir, config in zip(run_dirs, configs):
        ts = run_io.restore_latest(run_dir, algo, config)
        out = jax.device_get(evaluate(ts, jax.random.PRNGKey(seed)))
        row: dict[str, Any] = {"run": str(run_dir), "env_steps": int(ts.env_steps), "episodes_per_robot": episodes}
        sizes = run_io.group_sizes(config)
        for g in GROUPS:
            n = sizes[g] * episodes
            p = float(out[f"{g}_success"])  # nan for a group without robots
            row[g] = {
                "episodes": n,
                "success": p,
                "success_se": math.sqrt(p * (1 - p) / n) if n else float("nan"),
                "score": float(out[f"{g}_score"]),
                "length": float(out[f"{g}_length"]),
            }
        results.append(row)
    return results


def format_row(row: dict[str, Any]) -> str:
    def group(g: str) -> str:
        r = row[g]
        if not r["episodes"]:
            return f"{g} -"
        return f"{g} {r['success']:.3f} ± {r['success_se']:.3f} (n={r['episodes']}, score {r['score']:.0f})"

    return f"{row['run']}  @{row['env_steps']:,} steps  " + "  ".join(group(g) for g in GROUPS)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.episodes < 1:
            raise RunError(f"--episodes must be >= 1, got {args.episodes}")
        for d in args.runs:
            if not d.is_dir():
                raise RunError(f"{d} is not a directory")
        if args.json is not None:  # checked before the evaluation's work, not after it
            check_writable_file(args.json, "--json", overwrite=args.force)
        results = evaluate_runs(args.runs, args.episodes, args.seed)
    except RunError as e:
        print(f"python -m kuka_mjx.evaluate: error: {e}", file=sys.stderr)
        return 2
    for row in results:
        print(format_row(row))
    if args.json is not None:
        write_atomic(args.json, json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
