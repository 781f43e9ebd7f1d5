"""Where a sweep's groups train: in this process ("local"), in worker processes ("processes") or as
Ray tasks ("ray").

Each group of runs is one compiled program (runs.train_runs). The sweep holds the runs' locks
throughout. Locally (in this process or in worker processes on this machine) a group trains in its
run directories, so an interrupted group leaves the checkpoints it resumes from. A Ray task, which
may run on a machine without this filesystem, trains its group into a scratch directory of its own
and sends the run directories back as archives: an interrupted task leaves nothing to resume.
On a 2-core CPU one process keeps about 1.4 cores busy however many runs it batches, while two
processes side by side train 1.54x as fast as one (BENCHMARKS.md). That holds for one run per
process: with batches the dose grids measured the opposite (one process batching 10 runs ~45k
env-steps/s, two of 5 runs each ~25k together; one after the other, not side by side, cause not
measured), so time both before choosing.
"""

from __future__ import annotations

import concurrent.futures
import io
import multiprocessing
import os
import tarfile
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kuka_mjx import runs as run_io
from kuka_mjx import stop
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.rundir import LOCK_NAME, SWEEP_MARKER, naming, remove_run_files
from kuka_mjx.study.plan import Group, GroupFailed, Log


class _Progress:
    """Runs done / total, env-steps/s and ETA over the whole sweep, one line per group."""

    def __init__(self, total_runs: int, done_runs: int, groups: Sequence[Group], log: Log):
        self.total, self.done, self.n_groups, self.log = total_runs, done_runs, len(groups), log
        self.steps_left = sum(g.env_steps_left for g in groups)
        self.steps_done = 0
        self.t0 = time.perf_counter()

    def group_done(self, index: int, group: Group) -> None:
        self.done += len(group.runs)
        steps = group.env_steps_left
        self.steps_done += steps
        self.steps_left -= steps
        elapsed = time.perf_counter() - self.t0
        rate = self.steps_done / max(elapsed, 1e-9)
        self.log(
            f"group {index}/{self.n_groups} done: runs done {self.done}/{self.total}  "
            f"{rate:,.0f} env-steps/s over the sweep  ETA {self.steps_left / max(rate, 1e-9):,.0f}s"
        )


def train_groups(
    groups: list[Group],
    n_runs: int,
    n_done: int,
    backend: str,
    address: str | None,
    cpus_per_task: float,
    log: Log,
    workers: int | None = None,
) -> None:
    """Train `groups` (of a sweep of `n_runs`, `n_done` of them complete) where `backend` says."""
    progress = _Progress(n_runs, n_done, groups, log)
    if backend == "local":
        for i, group in enumerate(groups, 1):
            log(f"group {i}/{len(groups)}: training {', '.join(r.name for r in group.runs)}")
            prefix = f"[group {i}/{len(groups)}] "
            run_io.train_runs(
                [r.config for r in group.runs],
                [r.path for r in group.runs],
                resume=group.resume_updates is not None,
                log=lambda s, prefix=prefix: log(prefix + s),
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


def _label(names: Sequence[str]) -> str:
    return names[0] if len(names) == 1 else f"{names[0]} +{len(names) - 1} more"


def train_group_in_place(configs: list[TrainConfig], paths: list[Path], resume: bool, sweep_pid: int) -> list:
    """A worker process's body: train one group in its run directories, whose locks the sweep
    (process `sweep_pid`) holds. Returns nothing to unpack."""
    _exit_with(sweep_pid)
    run_io.enable_compilation_cache()
    label = _label([p.name for p in paths])
    run_io.train_runs(configs, paths, resume=resume, lock=False, log=lambda s: print(f"[{label}] {s}"))
    return []


_WATCHED: set[int] = set()


def _exit_with(sweep_pid: int) -> None:
    """Exit this worker as soon as the sweep that started it is gone (killed: it had no chance to
    stop its workers). The sweep's locks went with it, so another sweep may take the run
    directories; the newest checkpoint, written at every evaluation, is where that one resumes."""
    if sweep_pid in _WATCHED or sweep_pid == os.getpid():  # a pool's worker trains group after group;
        return  # a thread of the sweep itself (the tests' in-thread pool) has no sweep to outlive
    _WATCHED.add(sweep_pid)

    def watch() -> None:
        while os.getppid() == sweep_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-sweep", daemon=True).start()


def train_group_packed(configs: list[TrainConfig], names: list[str]) -> list[tuple[str, bytes]]:
    """A Ray task's or worker process's body: train one group into a scratch dir, return each run
    dir as a .tar.gz."""
    run_io.enable_compilation_cache()
    with tempfile.TemporaryDirectory(prefix="kuka_mjx_sweep_") as tmp:
        paths = [Path(tmp) / n for n in names]
        label = _label(names)
        run_io.train_runs(configs, paths, log=lambda s: print(f"[{label}] {s}"))
        return [(p.name, _pack(p)) for p in paths]


def _run_ray(groups: list[Group], address: str | None, cpus_per_task: float, progress: _Progress, log: Log) -> None:
    """Each group a Ray task; results unpacked into the results directory as tasks finish."""
    import ray

    if not ray.is_initialized():
        # address None starts a local instance; "auto" or "ray://host:10001" joins a cluster.
        ray.init(address=address, include_dashboard=False, log_to_driver=True)
    task = ray.remote(num_cpus=cpus_per_task)(train_group_packed)
    pending = {}
    for i, group in enumerate(groups, 1):
        ref = task.remote([r.config for r in group.runs], [r.name for r in group.runs])
        pending[ref] = (i, group)
        log(f"group {i}/{len(groups)}: submitted as a Ray task: {', '.join(r.name for r in group.runs)}")

    def finished() -> Any:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            i, group = pending.pop(ready[0])
            yield i, group, lambda ref=ready[0]: ray.get(ref)

    _gather(finished(), len(groups), "Ray task", progress, log)


def _run_processes(groups: list[Group], workers: int, progress: _Progress, log: Log) -> None:
    """Each group in one of `workers` local processes, in its run directories."""
    # Spawned, not forked: a forked child would inherit this process's JAX runtime and threads.
    context = multiprocessing.get_context("spawn")
    workers = min(workers, len(groups))
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
        pending = {}
        for i, group in enumerate(groups, 1):
            configs, paths = [r.config for r in group.runs], [r.path for r in group.runs]
            future = pool.submit(train_group_in_place, configs, paths, group.resume_updates is not None, os.getpid())
            pending[future] = (i, group)
            names = ", ".join(r.name for r in group.runs)
            log(f"group {i}/{len(groups)}: queued for {workers} worker process(es): {names}")
        try:
            _gather(_as_completed(pending), len(groups), "worker", progress, log)
        except BaseException:  # Ctrl-C, SIGTERM or a failed unpack: no worker may outlive the sweep
            _stop_workers(pool)
            raise


def _as_completed(pending: dict[Any, tuple[int, Group]]) -> Any:
    """(index, group, result) as the workers finish; a Ctrl-C or SIGTERM to this process (only a
    flag, STOP's) is seen within a fraction of a second, not after the running groups."""
    waiting = set(pending)
    while waiting:
        done, waiting = concurrent.futures.wait(waiting, timeout=0.2, return_when=concurrent.futures.FIRST_COMPLETED)
        for f in done:
            yield (*pending[f], f.result)
        stop.STOP.raise_if_requested()


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor, grace_s: float = 10.0) -> None:
    """Terminate the pool's worker processes (SIGTERM, then SIGKILL after `grace_s`): a worker
    writes a checkpoint at each evaluation, and a re-parented one would train on unlocked."""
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

    `finished` yields (index, group, result) with `result()` the packed runs (none from a group
    trained in place) or the error.
    """
    failed: list[int] = []
    first = ""
    for i, group, result in finished:
        try:
            packed = result()
        except Exception as e:  # a failed group must not lose the groups still running
            reason = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            log(f"group {i}/{n_groups} failed: {reason}")
            first = first or f"group {i}: {reason}"
            failed.append(i)
            continue
        for name, data in packed:
            dest = group.runs[0].path.parent
            dest.mkdir(parents=True, exist_ok=True)
            # _clear left the marker and the lock file: both stay, so a failed unpack leaves a
            # directory this sweep still holds and the same command clears again.
            remove_run_files(dest / name, keep={SWEEP_MARKER})
            _unpack(data, dest)
        progress.group_done(i, group)
    if failed:
        raise GroupFailed(
            f"{len(failed)} of {n_groups} {what}(s) failed (groups {failed}; {first}); rerun to retry them"
        )
