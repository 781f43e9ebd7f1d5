"""Sweeps: many (scenario, seed) runs trained as a few vmapped programs, resumably.

A sweep is a results directory holding one run directory per (scenario, seed), named
`<scenario>-s<seed>`, each in the layout of `run_io.train_runs` (what train.py writes).
Runs go through `train_runs` in groups of up to `batch`: seed, scenario and magnitude are
data on the leading run axis, so one compiled program trains a whole group, whatever its
mix of scenarios. On a 2-core CPU one process keeps about 1.4 cores busy however many runs
it batches (BENCHMARKS.md: 17 runs batched train 1.09x as fast as one run), while two
processes side by side train 1.54x as fast as one: that is the "processes" backend.

Resuming: rerunning the same sweep skips complete runs (final.json). An incomplete run
directory left by an interrupted sweep is cleared and that run restarts from scratch: runs
batched together must start at the same step, and a restart costs at most one group.
A complete run whose config differs from the one asked for is an error, never skipped.

Backends: "local" trains the groups one after another in this process; "processes" trains
them in `workers` local processes at once (each group in one, as a Ray task would); "ray"
makes every group a Ray task (`ray.remote`) that trains into a scratch directory on its worker and
sends the run directories back as archives, so the results land in the same directory
with or without a shared filesystem.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import io
import json
import math
import multiprocessing
import os
import re
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kuka_mjx import cli, stop, validate
from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.runs import options
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.rundir import (
    LOCK_NAME,
    SWEEP_MARKER,
    foreign_files,
    is_empty_run_dir,
    lock_runs,
    naming,
    remove_run_files,
    write_atomic,
)
from kuka_mjx.study.controls import CONTROLS, ControlError, control_config
from kuka_mjx.study.results import scenario_key

# `<scenario>[-m<magnitude>]-s<seed>`: '+' joins terms (IF5+EF5); -m names a grid run's magnitude
RUN_DIR = re.compile(
    r"^(?P<scenario>[A-Za-z0-9+-]+?)(?:-m(?P<magnitude>[0-9]+(?:\.[0-9]+)?))?"
    rf"(?:-(?P<control>{'|'.join(sorted(CONTROLS, key=len, reverse=True))}))?-s(?P<seed>[0-9]+)$"
)
# What sweeps.report writes next to the runs, and the re-evaluations it reads (README's workflow:
# kuka_mjx.evaluate --json DIR/evaluations.json, and --initial into DIR/initial.json); anything else makes a
# directory "not a sweep".
REPORT_FILES = re.compile(r"^(REPORT\.md|DOSE\.md|.*\.png|evaluations\.json|initial\.json|dose\.json)$")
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


def run_name(config: TrainConfig, control: str | None = None) -> str:
    """`<scenario>-s<seed>`, or `<scenario>-m<magnitude>-s<seed>` for a run of a set magnitude, with
    `-<control>` before the seed for a control run (study.controls): the report's summary key (what
    it pools seeds over) and the seed."""
    return f"{scenario_key(config)}{f'-{control}' if control else ''}-s{config.seed}"


def plan(
    base: TrainConfig,
    scenarios: Sequence[str | tuple[str, float | None]],
    seeds: Sequence[int],
    out: Path,
    controls: Sequence[str] = (),
) -> list[Run]:
    """Every (scenario, seed) run of the sweep, scenario-major; a scenario may be (name, magnitude).
    Each of `controls` adds its run of every run it applies to (study.controls), after all the
    shared runs: alone skips runs with no clean or no perturbed robot."""
    runs = []
    for s in scenarios:
        name, magnitude = (s, base.magnitude) if isinstance(s, str) else s
        for k in seeds:
            config = dataclasses.replace(base, scenario=name, magnitude=magnitude, seed=k)
            runs.append(Run(config, out / run_name(config)))
    for control in controls:
        for r in list(runs[: len(scenarios) * len(seeds)]):
            try:
                config = control_config(r.config, control)
            except ControlError:
                continue
            runs.append(Run(config, out / run_name(config, control)))
    return runs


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


class _Progress:
    """Runs done / total, env-steps/s and ETA over the whole sweep, one line per group."""

    def __init__(self, total_runs: int, done_runs: int, todo: Sequence[Run], n_groups: int, log: Log):
        self.total, self.done, self.n_groups, self.log = total_runs, done_runs, n_groups, log
        self.steps_left = sum(r.env_steps for r in todo)
        self.steps_done = 0
        self.t0 = time.perf_counter()

    def group_done(self, index: int, group: Sequence[Run]) -> None:
        self.done += len(group)
        steps = sum(r.env_steps for r in group)
        self.steps_done += steps
        self.steps_left -= steps
        elapsed = time.perf_counter() - self.t0
        rate = self.steps_done / max(elapsed, 1e-9)
        self.log(
            f"group {index}/{self.n_groups} done: runs done {self.done}/{self.total}  "
            f"{rate:,.0f} env-steps/s over the sweep  ETA {self.steps_left / max(rate, 1e-9):,.0f}s"
        )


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
    groups = make_groups(todo, batch)
    log(
        f"sweep: {len(runs)} runs, {len(done)} already complete (skipped), {len(todo)} to train "
        f"in {len(groups)} group(s) of <= {max((len(g) for g in groups), default=0)} runs ({backend})"
    )
    t0 = time.perf_counter()
    if not todo:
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
            for r in todo:
                _clear(r, log)
            _train_groups(groups, len(runs), len(done), todo, backend, address, cpus_per_task, log, workers)
    steps = sum(r.env_steps for r in todo)
    wall = time.perf_counter() - t0
    rate = steps / max(wall, 1e-9)
    log(f"sweep done: {len(todo)} run(s), {steps:,} env steps in {wall:,.0f}s ({rate:,.0f} env-steps/s)")
    return SweepResult([r.name for r in done], [r.name for r in todo], steps, wall)


def _train_groups(
    groups: list[list[Run]],
    n_runs: int,
    n_done: int,
    todo: list[Run],
    backend: str,
    address: str | None,
    cpus_per_task: float,
    log: Log,
    workers: int | None = None,
) -> None:
    progress = _Progress(n_runs, n_done, todo, len(groups), log)
    if backend == "local":
        for i, group in enumerate(groups, 1):
            log(f"group {i}/{len(groups)}: training {', '.join(r.name for r in group)}")
            prefix = f"[group {i}/{len(groups)}] "
            run_io.train_runs(
                [r.config for r in group], [r.path for r in group], log=lambda s, prefix=prefix: log(prefix + s)
            )
            progress.group_done(i, group)
    elif backend == "processes":
        _run_processes(groups, workers or 1, progress, log)
    else:
        _run_ray(groups, address, cpus_per_task, progress, log)


def _pack(path: Path) -> bytes:
    """`path` as a .tar.gz, without its lock file (the scratch directory's: the results
    directory keeps its own, held by this sweep) or a marker."""
    buf = io.BytesIO()
    skip = {f"{path.name}/{LOCK_NAME}", f"{path.name}/{SWEEP_MARKER}"}
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(path, arcname=path.name, filter=lambda t: None if t.name in skip else t)
    return buf.getvalue()


def _unpack(data: bytes, parent: Path) -> None:
    """Extract member by member, so that a failed write (a full disk) names its file."""
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        for member in tar:
            if Path(member.name).name in (LOCK_NAME, SWEEP_MARKER):  # never over the held lock
                continue
            with naming(parent / member.name):
                tar.extract(member, parent, filter="data")


def train_group_packed(configs: list[TrainConfig], names: list[str]) -> list[tuple[str, bytes]]:
    """A Ray task's or worker process's body: train one group into a scratch dir, return each run
    dir as a .tar.gz."""
    run_io.enable_compilation_cache()
    with tempfile.TemporaryDirectory(prefix="kuka_mjx_sweep_") as tmp:
        paths = [Path(tmp) / n for n in names]
        label = names[0] if len(names) == 1 else f"{names[0]} +{len(names) - 1} more"
        run_io.train_runs(configs, paths, log=lambda s: print(f"[{label}] {s}"))
        return [(p.name, _pack(p)) for p in paths]


def _run_ray(groups: list[list[Run]], address: str | None, cpus_per_task: float, progress: _Progress, log: Log) -> None:
    """Each group a Ray task; results unpacked into the results directory as tasks finish."""
    import ray

    if not ray.is_initialized():
        # address None starts a local instance; "auto" or "ray://host:10001" joins a cluster.
        ray.init(address=address, include_dashboard=False, log_to_driver=True)
    task = ray.remote(num_cpus=cpus_per_task)(train_group_packed)
    pending = {}
    for i, group in enumerate(groups, 1):
        ref = task.remote([r.config for r in group], [r.name for r in group])
        pending[ref] = (i, group)
        log(f"group {i}/{len(groups)}: submitted as a Ray task: {', '.join(r.name for r in group)}")

    def finished() -> Any:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            i, group = pending.pop(ready[0])
            yield i, group, lambda ref=ready[0]: ray.get(ref)

    _gather(finished(), len(groups), "Ray task", progress, log)


def _run_processes(groups: list[list[Run]], workers: int, progress: _Progress, log: Log) -> None:
    """Each group in one of `workers` local processes, as `_run_ray` does with Ray tasks."""
    # Spawned, not forked: a forked child would inherit this process's JAX runtime and threads.
    context = multiprocessing.get_context("spawn")
    workers = min(workers, len(groups))
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
        pending = {}
        for i, group in enumerate(groups, 1):
            future = pool.submit(train_group_packed, [r.config for r in group], [r.name for r in group])
            pending[future] = (i, group)
            log(f"group {i}/{len(groups)}: queued for {workers} worker process(es): {', '.join(r.name for r in group)}")
        try:
            _gather(_as_completed(pending), len(groups), "worker", progress, log)
        except BaseException:  # Ctrl-C, SIGTERM or a failed unpack: no worker may outlive the sweep
            _stop_workers(pool)
            raise


def _as_completed(pending: dict[Any, tuple[int, list[Run]]]) -> Any:
    """(index, group, result) as the workers finish; a Ctrl-C or SIGTERM to this process (only a
    flag, STOP's) is seen within a fraction of a second, not after the running groups."""
    waiting = set(pending)
    while waiting:
        done, waiting = concurrent.futures.wait(waiting, timeout=0.2, return_when=concurrent.futures.FIRST_COMPLETED)
        for f in done:
            yield (*pending[f], f.result)
        stop.STOP.raise_if_requested()


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor, grace_s: float = 10.0) -> None:
    """Terminate the pool's worker processes (SIGTERM, then SIGKILL after `grace_s`): their groups
    train into scratch directories that would be lost anyway, and a re-parented worker idles on."""
    processes = list(getattr(pool, "_processes", {}).values())  # the pool exposes no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.terminate()
    deadline = time.monotonic() + grace_s
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join()


def _gather(finished: Any, n_groups: int, what: str, progress: _Progress, log: Log) -> None:
    """Unpack each finished group's run directories into the results directory as it comes.

    `finished` yields (index, group, result) with `result()` the packed runs or the error.
    """
    failed = []
    for i, group, result in finished:
        try:
            packed = result()
        except Exception as e:  # a failed group must not lose the groups still running
            log(f"group {i}/{n_groups} failed: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            failed.append(i)
            continue
        for name, data in packed:
            dest = group[0].path.parent
            dest.mkdir(parents=True, exist_ok=True)
            # _clear left the marker and the lock file: both stay, so a failed unpack leaves a
            # directory this sweep still holds and the same command clears again.
            remove_run_files(dest / name, keep={SWEEP_MARKER})
            _unpack(data, dest)
        progress.group_done(i, group)
    if failed:
        raise GroupFailed(f"{len(failed)} of {n_groups} {what}(s) failed (groups {failed}); rerun to retry them")


# -- batched vs one after another -----------------------------------------------------------


def _train_seconds(run_dir: Path) -> tuple[float, float]:
    """(wall seconds of the whole run, seconds after its first evaluation): the second excludes compiling."""
    import csv

    with open(run_dir / "timing.csv", newline="") as f:
        walls = [float(r["wall_s"]) for r in csv.DictReader(f)]
    total = json.loads((run_dir / "final.json").read_text())["wall_s"]
    return total, walls[-1] - walls[0]


def compare_sequential(configs: Sequence[TrainConfig], root: Path, log: Log = print) -> dict[str, Any]:
    """Train `configs` as one batched program and then one run at a time, side by side.

    Writes root/batched/, root/sequential/ and root/speedup.json; returns the timings. The
    steady-state numbers leave out everything before each run's first evaluation (tracing
    and compiling, paid once per program shape; the persistent cache makes it cheap later).
    """
    configs = list(configs)
    steps = sum(c.num_updates * c.steps_per_update for c in configs)
    t0 = time.perf_counter()
    batched = [root / "batched" / run_name(c) for c in configs]
    run_io.train_runs(configs, batched, log=lambda s: log("[batched] " + s))
    batched_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    sequential = [root / "sequential" / run_name(c) for c in configs]
    for c, path in zip(configs, sequential):
        run_io.train_runs([c], [path], log=lambda s: log("[sequential] " + s))
    sequential_s = time.perf_counter() - t0
    batched_steady = _train_seconds(batched[0])[1]
    sequential_steady = sum(_train_seconds(p)[1] for p in sequential)
    result = {
        "runs": [run_name(c) for c in configs],
        "robots": configs[0].robots,
        "env_steps_per_run": steps // len(configs),
        "evaluations_per_run": sum(1 for _ in open(batched[0] / "metrics.csv")) - 1,
        "batched_s": batched_s,
        "sequential_s": sequential_s,
        "speedup": sequential_s / batched_s,
        "batched_steady_s": batched_steady,
        "sequential_steady_s": sequential_steady,
        "steady_speedup": sequential_steady / max(batched_steady, 1e-9),
        "batched_env_steps_per_s": steps / batched_s,
        "sequential_env_steps_per_s": steps / sequential_s,
    }
    write_atomic(root / "speedup.json", json.dumps(result, indent=2) + "\n")
    log(
        f"batched: {batched_s:,.1f}s ({result['batched_env_steps_per_s']:,.0f} env-steps/s); "
        f"one after another: {sequential_s:,.1f}s ({result['sequential_env_steps_per_s']:,.0f} env-steps/s); "
        f"speedup {result['speedup']:.2f}x (after the first evaluation, i.e. without compiling: "
        f"{batched_steady:,.1f}s vs {sequential_steady:,.1f}s, {result['steady_speedup']:.2f}x)"
    )
    return result


# -- command line (python -m sweeps.run, kuka-sweep) ----------------------------------------

CLI_USAGE = """Run the paper's study: scenarios x seeds, batched into a few vmapped training programs.

    python -m sweeps.run --scenarios all --seeds 0-2 --out results/     # 17 x 3 runs, 4M steps each
    python -m sweeps.run --scenarios base,OF15 --seeds 0,3 --steps 1e6 --preset fast --out results/
    python -m sweeps.run ... --batch 8                # at most 8 runs per compiled program
    python -m sweeps.run ... --backend processes      # groups in one process per core at once
    python -m sweeps.run ... --backend ray --address auto   # each group a Ray task on a cluster
    python -m sweeps.run ... --compare-sequential     # time batched vs one run after another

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
        + "; runs are named <scenario>[-m<magnitude>]-<control>-s<seed>",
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
    p.add_argument(
        "--compare-sequential",
        action="store_true",
        help="train the runs batched and then one by one into DIR/batched and DIR/sequential; print the speedup",
    )
    args = p.parse_args(argv)
    # The run options' bounds are train.py's (cli.add_config_option); this one is Ray's alone.
    if not 0 < args.cpus_per_task <= MAX_CPUS_PER_TASK:
        p.error(f"--cpus-per-task must be in (0, {MAX_CPUS_PER_TASK}], got {args.cpus_per_task}")
    if args.address is not None and args.backend != "ray":
        p.error("--address needs --backend ray")
    if args.workers is not None and args.backend != "processes":
        p.error("--workers needs --backend processes")
    if args.compare_sequential and args.backend != "local":
        p.error("--compare-sequential times this machine; it runs with --backend local only")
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
        if args.compare_sequential:
            if args.out.exists() and any(args.out.iterdir()):
                raise SweepError(f"--compare-sequential needs a new or empty --out; {args.out} is not empty")
        else:
            check_out_dir(args.out)
        run_io.check_writable_dir(args.out, "--out")
        runs = plan(base, scenarios, seeds, args.out, parse_controls(args.controls))
        for r in runs:
            r.config.check()
        if not args.compare_sequential:
            split_complete(runs)  # a mismatching complete run fails here, before any training
    except (SweepError, run_io.RunError, ValueError, TypeError) as e:
        print(f"sweeps.run: error: {e}", file=sys.stderr)
        return 2

    run_io.enable_compilation_cache()
    if args.compare_sequential:
        compare_sequential([r.config for r in runs], args.out)
        return 0
    try:
        stop.STOP.raise_if_requested()  # a signal during the checks above: nothing was touched yet
        result = run_sweep(runs, args.batch, args.backend, args.address, args.cpus_per_task, workers=args.workers)
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to continue (complete runs are kept)", file=sys.stderr)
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
