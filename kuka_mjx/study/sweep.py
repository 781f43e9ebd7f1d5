"""Sweeps: many (scenario, seed) runs trained as a few vmapped programs, resumably.

A sweep is a results directory holding one run directory per (scenario, seed), named
`<scenario>-s<seed>` (study/plan.py: grid runs and controls add to the name), each in the
layout of `run_io.train_runs` (what train.py writes).
Runs go through `train_runs` in groups of up to `batch`: seed, scenario and magnitude are
data on the leading run axis, so one compiled program trains a whole group, whatever its
mix of scenarios. On a 2-core CPU one process keeps about 1.4 cores busy however many runs
it batches (BENCHMARKS.md: 17 runs batched train 1.09x as fast as one run), while two
processes side by side train 1.54x as fast as one: that is the "processes" backend
(one run per process; for batches see study/backends.py).

Resuming: rerunning the same sweep skips complete runs (final.json). An incomplete run left
by an interrupted sweep (a Ctrl-C, a killed process, a session's end) continues from its newest
checkpoint, written at every evaluation: runs resumed at the same step batch together, as
runs batched together must be at one step. An incomplete run that cannot continue (no
complete checkpoint yet, another config, metrics that do not match its checkpoint) is cleared
and restarts from scratch; so is every incomplete run under the Ray backend, whose tasks train
in scratch directories of their own. A complete run whose config differs from the one asked
for is an error, never skipped.

The plan (names, grid, controls, batching) is study/plan.py; where the groups train
(local, processes, ray) study/backends.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from kuka_mjx import cli, stop
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs import options
from kuka_mjx.runs.checkpoint import load_config, verified_step
from kuka_mjx.runs.config import RunError, TrainConfig
from kuka_mjx.runs.metrics import RunFiles
from kuka_mjx.runs.rundir import (
    SWEEP_MARKER,
    foreign_files,
    is_empty_run_dir,
    lock_runs,
    remove_run_files,
    write_atomic,
)
from kuka_mjx.study.backends import train_groups
from kuka_mjx.study.controls import CONTROLS
from kuka_mjx.study.plan import (
    BACKENDS,
    GRID_COUNTS,
    MAX_CPUS_PER_TASK,
    MAX_SEEDS,
    REPORT_FILES,
    RUN_DIR,
    Group,
    GroupFailed,
    Log,
    Run,
    SweepError,
    check_out_dir,
    make_groups,
    parse_controls,
    parse_counts,
    parse_grid,
    parse_scenarios,
    parse_seeds,
    plan,
    run_name,
    split_complete,
)

__all__ = [  # the plan's names, used through this module by sweeps/, dose and the tests
    "BACKENDS", "GRID_COUNTS", "MAX_CPUS_PER_TASK", "MAX_SEEDS", "REPORT_FILES", "RUN_DIR", "GroupFailed", "Run",
    "SweepError", "SweepResult", "base_config", "check_out_dir", "main", "make_groups", "parse_args",
    "parse_controls", "parse_counts", "parse_grid", "parse_scenarios", "parse_seeds", "plan", "run_name",
    "run_sweep", "split_complete",
]  # fmt: skip


# -- training -----------------------------------------------------------------------------


@dataclasses.dataclass
class SweepResult:
    """What a sweep did: runs skipped and trained, env steps, wall time."""

    skipped: list[str]
    trained: list[str]
    env_steps: int
    wall_s: float

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / max(self.wall_s, 1e-9)


def check_clearable(run: Run) -> None:
    """An incomplete run may be cleared only if this sweep created it and it holds nothing else."""
    if not run.path.exists() or run.path.is_dir() and is_empty_run_dir(run.path):
        return
    if not run.path.is_dir():
        raise SweepError(f"{run.path} is a file, not a run directory; move it away or choose another --out")
    if not (run.path / SWEEP_MARKER).is_file():
        raise SweepError(
            f"{run.path} is incomplete and was not created by sweeps.run (no {SWEEP_MARKER}); "
            f"it is left alone: resume it with train.py --resume, or move it away"
        )
    extra = foreign_files(run.path)
    if extra:
        raise SweepError(f"{run.path} holds files the sweep did not write ({', '.join(extra)}); move them away")


def resumable_updates(run: Run) -> int | None:
    """The checkpoint (in updates) an incomplete run of this sweep continues from, or None if it
    must restart: no verified checkpoint, another config than the one asked for, or CSVs that do
    not hold exactly the evaluations up to the checkpoint (what train_runs' resume checks)."""
    try:  # load_config: a RunError without a config.json too
        if load_config(run.path) != run.config:
            return None
        updates = verified_step(run.path)
        RunFiles(run.path, run.config).reconcile(updates * run.config.steps_per_update)
    except RunError:
        return None
    return updates


def plan_groups(todo: Sequence[Run], batch: int | None, resume: bool) -> list[Group]:
    """The groups that train `todo`: runs that can resume first, batched by the step they resume
    at, then the fresh starts. Without `resume` every run starts afresh."""
    at: dict[int, list[Run]] = {}
    fresh = []
    for r in todo:
        updates = resumable_updates(r) if resume else None
        if updates is None:
            fresh.append(r)
        else:
            at.setdefault(updates, []).append(r)
    resumed = [Group(g, u) for u, same in sorted(at.items(), reverse=True) for g in make_groups(same, batch)]
    return resumed + [Group(g) for g in make_groups(fresh, batch)]


def _clear(run: Run, log: Log) -> None:
    """Remove what the sweep wrote in `run` (check_clearable first, under its lock) and mark it
    as the sweep's. The marker goes in first and stays: a failure at any later point (a full
    disk) leaves a directory the same command may clear again."""
    run.path.mkdir(parents=True, exist_ok=True)
    _mark(run.path)
    if not is_empty_run_dir(run.path):  # a new run's directory holds only its lock file here
        log(f"clearing incomplete run {run.name} (it restarts from scratch)")
    remove_run_files(run.path, keep={SWEEP_MARKER})


def _mark(path: Path) -> None:
    if not (path / SWEEP_MARKER).is_file():
        write_atomic(path / SWEEP_MARKER, "created by sweeps.run: it may clear this directory if incomplete\n")


def run_sweep(
    runs: Sequence[Run],
    batch: int | None = None,
    backend: str = "local",
    address: str | None = None,
    cpus_per_task: float = 1,
    log: Log = print,
    workers: int | None = None,
) -> SweepResult:
    """Train every incomplete run of `runs` in groups of up to `batch`; skip complete ones."""
    if backend not in BACKENDS:
        raise SweepError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if batch is not None and batch < 1:
        raise SweepError(f"--batch must be >= 1, got {batch}")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be >= 1, got {workers}")
    done, todo = split_complete(runs)
    if backend == "processes":
        workers = workers or os.cpu_count() or 1
        if batch is None:  # one group per worker, not all runs in one
            batch = max(1, -(-len(todo) // workers))
    t0 = time.perf_counter()
    if not todo:
        log(f"sweep: {len(runs)} runs, {len(done)} already complete (skipped), 0 to train")
        log("nothing to train")
        return SweepResult([r.name for r in done], [], 0, 0.0)
    # Existing directories are locked first (a process training in one is named, and nothing
    # of it is touched), then all are checked before any is cleared, and only then are the
    # missing ones created and locked; they are checked again under the lock, as another
    # process may have created one meanwhile. The locks are held until the sweep ends.
    with lock_runs([r.path for r in todo if r.path.is_dir()]):
        for r in todo:
            check_clearable(r)
        with lock_runs([r.path for r in todo]):  # nothing else may train in them meanwhile
            for r in todo:
                check_clearable(r)
            groups = plan_groups(todo, batch, resume=backend != "ray")
            n_resumed = sum(len(g.runs) for g in groups if g.resume_updates is not None)
            log(
                f"sweep: {len(runs)} runs, {len(done)} already complete (skipped), {len(todo)} to train "
                f"in {len(groups)} group(s) of <= {max(len(g.runs) for g in groups)} runs ({backend})"
                + (f"; {n_resumed} continue from their checkpoints" if n_resumed else "")
            )
            for g in groups:
                if g.resume_updates is None:
                    for r in g.runs:
                        _clear(r, log)
                else:
                    steps = g.resume_updates * g.runs[0].config.steps_per_update
                    log(f"resuming {', '.join(r.name for r in g.runs)} from {steps:,} env steps")
            train_groups(groups, len(runs), len(done), backend, address, cpus_per_task, log, workers)
    steps = sum(g.env_steps_left for g in groups)
    wall = time.perf_counter() - t0
    rate = steps / max(wall, 1e-9)
    log(f"sweep done: {len(todo)} run(s), {steps:,} env steps in {wall:,.0f}s ({rate:,.0f} env-steps/s)")
    return SweepResult([r.name for r in done], [r.name for r in todo], steps, wall)


# -- command line (python -m sweeps.run, kuka-sweep) ----------------------------------------

CLI_USAGE = """Run the paper's study: scenarios x seeds, batched into a few vmapped training programs.

    python -m sweeps.run --scenarios all --seeds 0-2 --out results/     # 17 x 3 runs, 4M steps each
    python -m sweeps.run --scenarios base,OF15 --seeds 0,3 --steps 1e6 --preset fast --out results/
    python -m sweeps.run ... --batch 8                # at most 8 runs per compiled program
    python -m sweeps.run ... --backend processes      # groups in one process per core at once
    python -m sweeps.run ... --backend ray --address auto   # each group a Ray task on a cluster

Each run lands in DIR/<scenario>-s<seed>/ in train.py's layout. Rerunning the same command
resumes: complete runs are skipped, incomplete ones are cleared and restarted (see
kuka_mjx/study/sweep.py). Then `python -m sweeps.report DIR` writes the report.
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:

    p = cli.Parser(prog="sweeps.run", description=CLI_USAGE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--scenarios",
        help="'all' (the paper's 17) or a comma list, e.g. base,OF15 (default: all, or none beside a grid)",
    )
    p.add_argument(
        "--magnitudes-grid",
        metavar="KIND:LO..HIxN",
        help="dose-response runs: each KIND at N magnitudes spaced geometrically from LO to HI (or "
        "KIND:M1,M2,...) in the kind's unit, with each of --counts perturbed robots; kinds join by ';' "
        "(e.g. 'OF:0.00025..0.005x5;IF:0.001..0.02x5'); runs are named <scenario>-m<magnitude>-s<seed>",
    )
    p.add_argument(
        "--counts",
        default=",".join(map(str, GRID_COUNTS)),
        help=f"perturbed robots per --magnitudes-grid scenario (default {','.join(map(str, GRID_COUNTS))})",
    )
    p.add_argument(
        "--controls",
        help="also train each run's controls, a comma list of: "
        + "; ".join(f"{k} ({v})" for k, v in CONTROLS.items())
        + "; runs are named <scenario>[-m<magnitude>]-<control>-s<seed>, clean-alone base<robots>-clean-alone-s<seed>",
    )
    p.add_argument(
        "--controls-only",
        action="store_true",
        help="train the --controls' runs and not the runs they control (a reference trained elsewhere, "
        "e.g. a control at another budget than its shared run's)",
    )
    p.add_argument("--seeds", default="0-2", help="'0-2' or '0,3,5' (default 0-2)")
    p.add_argument("--out", type=Path, required=True, help="results directory (created, or reused to resume)")
    options.add_run_options(p)
    p.add_argument(
        "--batch",
        type=cli.bounded(1, MAX_SEEDS * len(pert.SCENARIO_NAMES)),
        help="at most this many runs per compiled program (default: all at once); an interrupted group "
        "restarts from scratch, so smaller groups bound what an interruption costs",
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local (this process), processes (--workers local processes at once) or ray",
    )
    p.add_argument(
        "--workers",
        type=cli.bounded(1, 4096),
        help="processes of --backend processes (default: one per core; on 2 cores two train 1.5x as fast as one)",
    )
    p.add_argument("--address", help="Ray cluster address ('auto', 'ray://host:10001'); default: a local Ray")
    p.add_argument(
        "--cpus-per-task",
        type=cli.number,
        default=1,
        help="CPUs Ray reserves per group: a node's core count gives each program a node (default 1)",
    )
    args = p.parse_args(argv)
    # The run options' bounds are train.py's (cli.add_config_option); this one is Ray's alone.
    if not 0 < args.cpus_per_task <= MAX_CPUS_PER_TASK:
        p.error(f"--cpus-per-task must be in (0, {MAX_CPUS_PER_TASK}], got {args.cpus_per_task}")
    if args.address is not None and args.backend != "ray":
        p.error("--address needs --backend ray")
    if args.workers is not None and args.backend != "processes":
        p.error("--workers needs --backend processes")
    if args.controls_only and not args.controls:
        p.error("--controls-only needs --controls")
    return args


def base_config(args: argparse.Namespace) -> TrainConfig:
    """The config every run shares: preset, --set and the given options (scenario, magnitude and seed
    set per run)."""
    return options.config_from(args, options.SHARED, per_run=False)


def main(argv: list[str] | None = None) -> int:
    """sweeps.run; Ctrl-C or SIGTERM: a training group stops at its next evaluation, then exit 130 and one line."""
    return stop.command("sweeps.run", lambda: _main(argv), immediate=False)


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    try:
        base = base_config(args)
        scenarios: list[str | tuple[str, float]] = []
        if args.scenarios is not None or args.magnitudes_grid is None:
            scenarios += parse_scenarios(args.scenarios or "all", base.robots)
        if args.magnitudes_grid is not None:
            scenarios += parse_grid(args.magnitudes_grid, parse_counts(args.counts, base.robots), base.robots)
        seeds = parse_seeds(args.seeds)
        check_out_dir(args.out)
        run_io.check_writable_dir(args.out, "--out")
        runs = plan(base, scenarios, seeds, args.out, parse_controls(args.controls), args.controls_only)
        if args.controls_only and not runs:
            raise SweepError(f"--controls-only: --controls {args.controls} applies to none of the planned runs")
        for r in runs:
            r.config.check()
        split_complete(runs)  # a mismatching complete run fails here, before any training
    except (SweepError, run_io.RunError, ValueError, TypeError) as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 2

    run_io.enable_compilation_cache()
    try:
        stop.STOP.raise_if_requested()  # a signal during the checks above: nothing was touched yet
        result = run_sweep(runs, args.batch, args.backend, args.address, args.cpus_per_task, workers=args.workers)
    except KeyboardInterrupt:
        print("sweeps.run: interrupted; rerun the same command to continue (complete runs are kept)", file=sys.stderr)
        return 130
    except (SweepError, run_io.RunError) as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk or a failing device while training: one line, as train.py
        where = f" {e.filename}" if e.filename else ""
        reason = e.strerror or " ".join(str(e).split()) or type(e).__name__
        print(f"sweeps.run: error: cannot write{where} ({reason}); fix it and rerun the same command "
              "(complete runs are kept)", file=sys.stderr)  # fmt: skip
        return 2
    except GroupFailed as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 1
    n = len(result.skipped) + len(result.trained)
    print(f"results in {args.out} ({n} runs); report: python -m sweeps.report {args.out}")
    return 0
