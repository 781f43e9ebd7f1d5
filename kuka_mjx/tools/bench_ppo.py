"""PPO training measured: env-steps/s and the time to the first update of one run, of runs batched
in one program, and of one run in each of several processes at once."""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp

from kuka_mjx import perturbations as pert
from kuka_mjx.runs.config import TrainConfig, make_algo
from kuka_mjx.tools.bench_plan import Plan
from kuka_mjx.tools.bench_timing import at_once, block, compile_aot, time_loop


def measure_ppo(plan: Plan, seed: int = 0, runs: int = 1, barrier: Any = None) -> dict[str, Any]:
    """PPO training env-steps/s at `plan.ppo_robots` robots, and the time to its first update.

    Compiled as `runs.train_runs` does (a vmapped batch of `runs` runs: train.py's is one; a
    sweep's group, many; the paper's scenarios in turn, IV25 first), so the figure is what a
    training run sees between evaluations (evaluation excluded), summed over the runs.
    `barrier`: waited on after compiling, so processes measured together time the same seconds.
    """
    t0 = time.perf_counter()
    order = pert.SCENARIO_NAMES[pert.SCENARIO_NAMES.index("IV25") :] + pert.SCENARIO_NAMES
    names = [order[i % len(order)] for i in range(runs)]
    configs = [TrainConfig(scenario=name, robots=plan.ppo_robots, seed=seed + i) for i, name in enumerate(names)]
    cfg = configs[0]
    algo = make_algo(cfg)
    construct_s = time.perf_counter() - t0
    stack = [c.make_scenario().stacked(algo.env.sensor_size) for c in configs]
    perts = jax.tree.map(lambda *xs: jnp.stack(xs), *stack)
    keys = jnp.stack([jax.random.PRNGKey(c.seed) for c in configs])
    t1 = time.perf_counter()
    ts = block(jax.jit(jax.vmap(algo.init))(keys, perts))
    init_s = time.perf_counter() - t1
    train = jax.vmap(algo.train_updates, in_axes=(0, None))
    # The update count is a traced argument: every chunk length reuses this program.
    compiled, compile_s = compile_aot(train, ts, 1)
    t2 = time.perf_counter()
    ts, _ = block(compiled(ts, 1))
    first_update_s = time.perf_counter() - t2
    time_to_first = time.perf_counter() - t0
    if barrier is not None:
        barrier.wait()

    k = plan.ppo_updates_per_call
    steps0, cpu0 = int(ts.env_steps.sum()), time.process_time()
    (ts, _), calls, elapsed = time_loop(lambda c: compiled(c[0], k), (ts, None), plan.ppo_seconds)
    cores_busy = (time.process_time() - cpu0) / elapsed
    env_steps = int(ts.env_steps.sum()) - steps0  # the trainer's own count of env steps collected
    return {
        "robots": cfg.robots,
        "runs": runs,
        "scenario": cfg.scenario if runs == 1 else f"{runs} scenarios",
        "steps_per_update": cfg.steps_per_update,
        "updates_per_call": k,
        "construct_s": construct_s,
        "init_s": init_s,
        "compile_s": compile_s,
        "first_update_s": first_update_s,
        "time_to_first_update_s": time_to_first,
        "calls": calls,
        "env_steps_per_s": env_steps / elapsed,
        "cores_busy": cores_busy,
    }


def _ppo_worker(barrier: Any, queue: Any, plan: Plan, seed: int) -> None:
    """One process of `measure_ppo_processes`: its `measure_ppo` row, timed from the barrier."""
    queue.put(measure_ppo(plan, seed, barrier=barrier))


def measure_ppo_processes(plan: Plan, processes: int) -> dict[str, Any]:
    """One training run in each of `processes` processes at once (sweeps.run --backend processes):
    their summed env-steps/s, timed over the same seconds."""
    rows = at_once(_ppo_worker, processes, plan)
    return {
        "robots": plan.ppo_robots,
        "processes": processes,
        "env_steps_per_s": sum(r["env_steps_per_s"] for r in rows),
        "cores_busy": sum(r["cores_busy"] for r in rows),
        "per_process_env_steps_per_s": [r["env_steps_per_s"] for r in rows],
    }
