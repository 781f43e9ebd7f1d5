"""Where a sweep's groups train: in this process ("local"), in worker processes ("processes") or as
Ray tasks ("ray").

Each group of runs is one compiled program (runs.train_runs). A worker process or a Ray task trains
its group into a scratch directory of its own and sends the run directories back as archives, so the
results land in the same directory with or without a shared filesystem; the sweep holds the runs'
locks meanwhile. On a 2-core CPU one process keeps about 1.4 cores busy however many runs it batches,
while two processes side by side train 1.54x as fast as one (BENCHMARKS.md).
"""

from __future__ import annotations

import concurrent.futures
import io
import multiprocessing
import tarfile
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kuka_mjx import runs as run_io
from kuka_mjx import stop
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.runs.rundir import LOCK_NAME, SWEEP_MARKER, naming, remove_run_files
from kuka_mjx.study.plan import GroupFailed, Log, Run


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


def train_groups(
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
