"""The timing tools every benchmark measurement shares: cores, compiling ahead of time, timed loops,
and processes measured at once."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable
from typing import Any

import jax


def cpu_cores() -> int:
    """Cores this process may run on (the affinity mask, which containers narrow)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def block(x: Any) -> Any:
    """`x` once JAX has computed it (the end of a timed call)."""
    return jax.block_until_ready(x)


def time_loop(call: Callable[[Any], Any], carry: Any, seconds: float, min_calls: int = 2) -> tuple[Any, int, float]:
    """Call `carry = call(carry)` until `seconds` have passed (at least `min_calls` times)."""
    calls, t0 = 0, time.perf_counter()
    while True:
        carry = block(call(carry))
        calls += 1
        elapsed = time.perf_counter() - t0
        if calls >= min_calls and elapsed >= seconds:
            return carry, calls, elapsed


def compile_aot(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Compile `fn` for `args` ahead of time; the seconds spent tracing, lowering, compiling."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def at_once(worker: Callable[..., None], processes: int, *args: Any) -> list[Any]:
    """What `worker(barrier, queue, *args, i)` puts on the queue, from `processes` processes at once.

    Each worker waits on the barrier once it is ready, so all time the same seconds. Spawned, not
    forked: forking a process that has started JAX's thread pools is unsafe.
    """
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    procs = [ctx.Process(target=worker, args=(barrier, queue, *args, i)) for i in range(processes)]
    for p in procs:
        p.start()
    results = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return results
