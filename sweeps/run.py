"""Run the paper's study: scenarios x seeds, batched into a few vmapped training programs.

    python -m sweeps.run --scenarios all --seeds 0-2 --out results/     # 17 x 3 runs, 4M steps each
    python -m sweeps.run --scenarios base,OF15 --seeds 0,3 --steps 1e6 --preset fast --out results/
    python -m sweeps.run ... --batch 8                # at most 8 runs per compiled program
    python -m sweeps.run ... --backend ray --address auto   # each group a Ray task on a cluster
    python -m sweeps.run ... --compare-sequential     # time batched vs one run after another

Each run lands in DIR/<scenario>-s<seed>/ in train.py's layout. Rerunning the same command
resumes: complete runs are skipped, incomplete ones are cleared and restarted (see
kuka_mjx/sweep.py). Then `python -m sweeps.report DIR` writes the report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kuka_mjx import cli


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from kuka_mjx.ppo import DEFAULT_PRESET, PRESETS
    from kuka_mjx.sweep import BACKENDS

    p = cli.Parser(prog="sweeps.run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", default="all", help="'all' (the paper's 17) or a comma list, e.g. base,OF15")
    p.add_argument("--seeds", default="0-2", help="'0-2' or '0,3,5' (default 0-2)")
    p.add_argument("--out", type=Path, required=True, help="results directory (created, or reused to resume)")
    p.add_argument("--steps", type=cli.steps, help="total environment steps per run, e.g. 4e6 (default 4e6)")
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=DEFAULT_PRESET,
        help=f"hyperparameter preset, as train.py's (default {DEFAULT_PRESET})",
    )
    p.add_argument("--robots", type=int, help="robots sharing the policy (default 30)")
    p.add_argument("--max-episode-steps", type=int, help="episode time limit in control steps (default 1200)")
    p.add_argument("--eval-every", type=cli.steps, help="environment steps between evaluations (default 4e5)")
    p.add_argument("--eval-episodes", type=int, help="deterministic evaluation episodes per robot (default 2)")
    p.add_argument(
        "--batch",
        type=int,
        help="at most this many runs per compiled program (default: all at once); an interrupted group "
        "restarts from scratch, so smaller groups bound what an interruption costs",
    )
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local (this process) or ray")
    p.add_argument("--address", help="Ray cluster address ('auto', 'ray://host:10001'); default: a local Ray")
    p.add_argument(
        "--cpus-per-task",
        type=float,
        default=1,
        help="CPUs Ray reserves per group: a node's core count gives each program a node (default 1)",
    )
    p.add_argument(
        "--compare-sequential",
        action="store_true",
        help="train the runs batched and then one by one into DIR/batched and DIR/sequential; print the speedup",
    )
    args = p.parse_args(argv)
    if args.steps is not None and args.steps <= 0:
        p.error(f"--steps must be > 0, got {args.steps}")
    for flag in ("robots", "max_episode_steps", "eval_every", "eval_episodes", "batch", "cpus_per_task"):
        value = getattr(args, flag)
        if value is not None and value <= 0:
            p.error(f"--{flag.replace('_', '-')} must be > 0, got {value}")
    if args.address is not None and args.backend != "ray":
        p.error("--address needs --backend ray")
    if args.compare_sequential and args.backend != "local":
        p.error("--compare-sequential times this machine; it runs with --backend local only")
    return args


_OPTION_FIELDS = {
    "steps": "total_steps",
    "robots": "robots",
    "max_episode_steps": "max_episode_steps",
    "eval_every": "eval_every",
    "eval_episodes": "eval_episodes",
}


def base_config(args: argparse.Namespace):  # -> TrainConfig
    """The config every run shares: preset + given options (scenario and seed set per run)."""
    return cli.config_from_options(args, _OPTION_FIELDS, args.preset)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from kuka_mjx import experiment, sweep

    try:
        base = base_config(args)
        scenarios = sweep.parse_scenarios(args.scenarios, base.robots)
        seeds = sweep.parse_seeds(args.seeds)
        if args.compare_sequential:
            if args.out.exists() and any(args.out.iterdir()):
                raise sweep.SweepError(f"--compare-sequential needs a new or empty --out; {args.out} is not empty")
        else:
            sweep.check_out_dir(args.out)
        runs = sweep.plan(base, scenarios, seeds, args.out)
        if not args.compare_sequential:
            sweep.split_complete(runs)  # a mismatching complete run fails here, before any training
    except sweep.SweepError as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 2

    experiment.enable_compilation_cache()
    if args.compare_sequential:
        sweep.compare_sequential([r.config for r in runs], args.out)
        return 0
    try:
        result = sweep.run_sweep(runs, args.batch, args.backend, args.address, args.cpus_per_task)
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to continue (complete runs are kept)", file=sys.stderr)
        return 130
    except (sweep.SweepError, experiment.RunError) as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 2
    except sweep.GroupFailed as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 1
    n = len(result.skipped) + len(result.trained)
    print(f"results in {args.out} ({n} runs); report: python -m sweeps.report {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
