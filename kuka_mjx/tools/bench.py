"""Throughput benchmark: the MJX reach env, PPO training, C MuJoCo and PyBullet, side by side.

    python -m kuka_mjx.bench [--out DIR] [--quick]

One run measures, on this machine and in this order (so the ratios compare like with like):

  1. C MuJoCo `mj_step` on the same MJCF, one thread, and one process per core at once;
     "the CPU limit" is the single-thread rate x the number of cores; and, for the kinematic
     arm (the default), C MuJoCo doing its work: `mj_kinematics` + `mj_jacSite` + the 6x6
     Cholesky solve of the IK per step ("the kinematic limit", x cores), and the C-MuJoCo twin
     (kuka_mjx.envs.mujoco_reach: the same work with the task math in numpy);
  2. PyBullet's own `KukaGymEnv` with random actions in one process (optional extra
     `[compare]`; skipped if pybullet or gym are missing);
  3. the MJX reach env (`RobotBatch`: IK, reward, perturbations, auto-reset) with random
     actions, a `lax.scan` of steps inside one compiled program, at 1, 30, 1024, 4096 robots;
  4. PPO training (`ppo.PPO.train_updates`, compiled the way `runs.train_runs` does)
     at 30 robots, the time to its first training step, the same with 17 runs batched in
     one program (a seed of the whole study), and one run in each of one process per core
     at once (sweeps.run --backend processes);
  5. a breakdown of one batch step at 1024 robots into its parts (MJX physics stages, IK,
     random numbers, the rest of the task, auto-reset), each compiled and timed on its own.

Writes DIR/bench.json and DIR/bench.md and prints the Markdown. A full run takes ~5 min on
two cores, most of it compiling; `--quick` (1 and 30 robots, short timings, the profile at
30 robots) is a smoke test of ~2.5 min. Speed is noisy on a shared machine: only ratios
measured in one run count.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import gc
import importlib
import importlib.metadata
import importlib.util
import io
import json
import multiprocessing as mp
import os
import platform
import random
import sys
import time
import types
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from kuka_mjx import cli, stop
from kuka_mjx import perturbations as pert
from kuka_mjx.agents.ppo.train import PPO
from kuka_mjx.envs.mujoco_reach import MujocoReach
from kuka_mjx.envs.reach import ASSET, ReachConfig, ReachEnv, ik_joint_step, load_model, rate_limit
from kuka_mjx.envs.wrappers import training_env
from kuka_mjx.runs.config import RunError, TrainConfig, make_algo
from kuka_mjx.runs.rundir import check_writable_dir, check_writable_file, write_atomic

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "numpy", "pybullet", "gym")
# Targets of the foundation issue, at 1024 robots.
TARGET_VS_PYBULLET = 30.0
TARGET_VS_CMUJOCO = 0.40
SKIPPED_PYBULLET = "skipped (install .[compare])"
SKIPPED_PPO = "skipped (not in this plan)"
OUTPUTS = ("bench.json", "bench.md")  # what --out receives


@dataclasses.dataclass(frozen=True)
class Plan:
    """Sizes and durations of one benchmark run."""

    env_robots: tuple[int, ...] = (1, 30, 1024, 4096)
    env_steps: int = 100  # steps per compiled call (one lax.scan)
    env_seconds: float = 4.0  # timed wall-clock per size, after compilation
    ppo_robots: int = 30
    ppo_updates_per_call: int = 4
    ppo_seconds: float = 15.0
    ppo_batched_runs: int = 17  # one seed of the paper's 17 scenarios in one program; 0: skip
    ppo_processes: bool = True  # one run per core in that many processes at once
    ppo_before: bool = True  # PPO's shuffle before 2026-12-15 (PerLeafShufflePPO), 1 run and batched
    cmujoco_seconds: float = 4.0
    pybullet_seconds: float = 12.0  # long enough for several episodes (resets, scripted grasps)
    profile_robots: int = 1024
    arm_robots: int = 1024  # the kinematic (default) and the dynamic arm, measured side by side
    profile_steps: int = 50
    profile_seconds: float = 1.5
    # Parts of the breakdown to run (keys of `profile_parts`); None: all of them. Each costs
    # a compile, so the unit test picks a cheap few.
    profile_only: tuple[str, ...] | None = None
    ppo: bool = True  # the PPO section (its compile alone takes ~30-50 s)

    @classmethod
    def quick(cls) -> Plan:
        return cls(
            env_robots=(1, 30),
            env_steps=10,
            env_seconds=0.3,
            ppo_updates_per_call=1,
            ppo_seconds=0.5,
            ppo_batched_runs=2,
            cmujoco_seconds=0.3,
            pybullet_seconds=0.5,
            profile_robots=30,
            arm_robots=30,
            profile_steps=5,
            profile_seconds=0.2,
        )


# -- helpers ------------------------------------------------------------------------


def cpu_cores() -> int:
    """Cores this process may run on (the affinity mask, which containers narrow)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = None
    return out


def scenario_for(robots: int) -> pert.Scenario:
    """IV25 (25 robots with per-step observation noise) when it fits, else all clean."""
    return pert.scenario("IV25", robots=robots) if robots >= 25 else pert.scenario("base", robots=robots)


def _block(x: Any) -> Any:
    return jax.block_until_ready(x)


def time_loop(call: Callable[[Any], Any], carry: Any, seconds: float, min_calls: int = 2) -> tuple[Any, int, float]:
    """Call `carry = call(carry)` until `seconds` have passed (at least `min_calls` times)."""
    calls, t0 = 0, time.perf_counter()
    while True:
        carry = _block(call(carry))
        calls += 1
        elapsed = time.perf_counter() - t0
        if calls >= min_calls and elapsed >= seconds:
            return carry, calls, elapsed


def compile_aot(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Compile `fn` for `args` ahead of time; the seconds spent tracing, lowering, compiling."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


# -- C MuJoCo -----------------------------------------------------------------------


def cmujoco_rate(seconds: float, seed: int = 0) -> tuple[int, float]:
    """Steps of plain `mujoco.mj_step` on the reach MJCF in one thread: (steps, seconds).

    New random joint targets every 100 steps, as a policy would move the arm; the Python
    call overhead of mj_step is included, as it is in any Python-driven C MuJoCo env.
    """
    model = load_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    lo, hi = model.actuator_ctrlrange.T
    steps, t0 = 0, time.perf_counter()
    while True:
        data.ctrl[:] = rng.uniform(lo, hi)
        for _ in range(100):
            mujoco.mj_step(model, data)
        steps += 100
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps, elapsed


def cmujoco_rollout_rate(seconds: float, seed: int = 0) -> float | None:
    """Steps/s of `mujoco.rollout` (the stepping loop in C, no Python per step), one thread."""
    try:
        from mujoco import rollout
    except ImportError:
        return None
    model = load_model()
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros((1, mujoco.mj_stateSize(model, spec)))
    mujoco.mj_getState(model, data, state0[0], spec)
    rng = np.random.default_rng(seed)
    lo, hi = model.actuator_ctrlrange.T
    nstep = 2000
    ctrl = np.repeat(rng.uniform(lo, hi, (nstep // 100, model.nu)), 100, axis=0)[None]
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or steps == 0:
        rollout.rollout(model, data, state0, ctrl)
        steps += nstep
    return steps / (time.perf_counter() - t0)


def cmujoco_kinematic_rate(seconds: float, seed: int = 0, damping: float = 0.05) -> float:
    """Steps/s of the kinematic arm's work in C MuJoCo, one thread: per step `mj_kinematics`,
    `mj_jacSite` at the fingertip, A = J J^T + damping^2 I, its Cholesky factor and one solve
    (`mju_cholFactor`, `mju_cholSolve`) and dq = J^T x (`mju_mulMatTVec`).

    Each is one C call from Python; the task's few dozen flops of observation, reward and the
    position law are left out (in C they cost next to nothing), so this is what C MuJoCo doing
    the same work could reach: a limit, not a rival env.
    """
    model = load_model()
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "fingertip")
    nv = model.nv
    jac = np.zeros((6, nv))
    jjt, x, dq = np.zeros((6, 6)), np.zeros(6), np.zeros(nv)
    error = np.random.default_rng(seed).normal(0.0, 1e-3, 6)
    lo, hi = model.jnt_range.T
    steps, t0 = 0, time.perf_counter()
    while True:
        for _ in range(100):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site)
            mujoco.mju_mulMatMatT(jjt, jac, jac)
            jjt[np.diag_indices(6)] += damping**2
            mujoco.mju_cholFactor(jjt, 0.0)
            mujoco.mju_cholSolve(x, jjt, error)
            mujoco.mju_mulMatTVec(dq, jac, x)
            data.qpos[:nv] = np.clip(data.qpos[:nv] + 0.3 * dq, lo, hi)
        steps += 100
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps / elapsed


def twin_rate(seconds: float, seed: int = 0) -> float:
    """Steps/s of the C-MuJoCo twin env (MujocoReach, kinematic arm: the MJX env's work with the
    task math in numpy) with random actions and its resets, one thread."""
    env = MujocoReach(seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    steps, t0 = 0, time.perf_counter()
    while True:
        for a in rng.uniform(-1.0, 1.0, (100, env.action_size)):
            if env.step(a)[2]:
                env.reset()
        steps += 100
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps / elapsed


def _at_once(worker: Callable[..., None], processes: int, *args: Any) -> list[Any]:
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


def _cmujoco_worker(barrier: Any, queue: Any, seconds: float, seed: int) -> None:
    # Everything is imported before the barrier, so all processes step at the same time.
    barrier.wait()
    queue.put(cmujoco_rate(seconds, seed))


def cmujoco_multiprocess_rate(processes: int, seconds: float) -> float:
    """Total mj_step/s of `processes` processes stepping at once (checks the x cores assumption)."""
    return sum(steps / elapsed for steps, elapsed in _at_once(_cmujoco_worker, processes, seconds))


def measure_cmujoco(plan: Plan) -> dict[str, Any]:
    cores = cpu_cores()
    steps, elapsed = cmujoco_rate(plan.cmujoco_seconds)
    single = steps / elapsed
    kinematic = cmujoco_kinematic_rate(plan.cmujoco_seconds)
    return {
        "asset": ASSET.name,
        "single_thread_steps_per_s": single,
        "cores": cores,
        "limit_steps_per_s": single * cores,
        "multiprocess_steps_per_s": cmujoco_multiprocess_rate(cores, plan.cmujoco_seconds),
        "rollout_single_thread_steps_per_s": cmujoco_rollout_rate(plan.cmujoco_seconds),
        "kinematic_single_thread_steps_per_s": kinematic,
        "kinematic_limit_steps_per_s": kinematic * cores,
        "twin_single_thread_steps_per_s": twin_rate(plan.cmujoco_seconds),
    }


# -- PyBullet -----------------------------------------------------------------------


def load_kuka_gym_env() -> type | None:
    """pybullet_envs.bullet.kukaGymEnv.KukaGymEnv, or None if pybullet/gym are not installed.

    `pybullet_envs/__init__.py` registers its envs with gym's registry in a way gym 0.26
    rejects, and `pybullet_envs/bullet/__init__.py` imports every env of the package, so
    both packages are stood in for by empty modules whose __path__ points at the real
    folders: only kukaGymEnv.py and its kuka.py run.
    """
    # Located, not imported: importing gym prints a notice, silenced below with the rest.
    if any(importlib.util.find_spec(name) is None for name in ("gym", "pybullet", "pybullet_data")):
        return None
    spec = importlib.util.find_spec("pybullet_envs")  # locates the package without running it
    if spec is None or not spec.submodule_search_locations:
        return None
    root = Path(list(spec.submodule_search_locations)[0])
    saved = {k: sys.modules.get(k) for k in ("pybullet_envs", "pybullet_envs.bullet", "pkg_resources")}
    try:
        for name, path in (("pybullet_envs", root), ("pybullet_envs.bullet", root / "bullet")):
            if not isinstance(sys.modules.get(name), types.ModuleType):
                stub = types.ModuleType(name)
                stub.__path__ = [str(path)]
                sys.modules[name] = stub
        try:
            import pkg_resources  # noqa: F401  (kukaGymEnv imports parse_version from it)
        except ImportError:  # setuptools >= 81 dropped it; packaging has the same function
            from packaging.version import parse

            sys.modules["pkg_resources"] = types.SimpleNamespace(parse_version=parse)  # type: ignore[assignment]
        quiet = contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO())
        with quiet[0], quiet[1], warnings.catch_warnings():
            warnings.simplefilter("ignore")  # it prints its folder; gym prints a notice about itself
            module = importlib.import_module("pybullet_envs.bullet.kukaGymEnv")
        return module.KukaGymEnv
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def measure_pybullet(plan: Plan, seed: int = 0) -> dict[str, Any] | str:
    """KukaGymEnv(renders=False, isDiscrete=False) with uniform random actions, one process.

    Two rates: over the whole wall-clock (episode resets and, when the gripper reaches the
    tray, the env's own scripted 1,100-step grasp included), and over the step() calls
    that did not end an episode: the env's stepping speed, the fairer (higher) reference.
    """
    env_cls = load_kuka_gym_env()
    if env_cls is None:
        return SKIPPED_PYBULLET
    random.seed(seed)  # the env draws block poses from Python's `random`
    rng = np.random.default_rng(seed)
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = env_cls(renders=False, isDiscrete=False)
        env.reset()
        steps = episodes = 0
        step_time = 0.0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < plan.pybullet_seconds:
            ts = time.perf_counter()
            _, _, done, _ = env.step(rng.uniform(-1.0, 1.0, 3))
            if done:
                env.reset()
                episodes += 1
            else:
                step_time += time.perf_counter() - ts
            steps += 1
        wall = time.perf_counter() - t0
        del env  # its __del__ disconnects from the physics server
        gc.collect()
    return {
        "env": "pybullet_envs.bullet.kukaGymEnv.KukaGymEnv(renders=False, isDiscrete=False)",
        "steps": steps,
        "episodes_ended": episodes,
        "env_steps_per_s": steps / wall,
        "step_only_steps_per_s": (steps - episodes) / max(step_time, 1e-9),
    }


# -- MJX reach env ------------------------------------------------------------------


def measure_env(env: ReachEnv, robots: int, plan: Plan, seed: int = 0) -> dict[str, Any]:
    """Env-steps/s of `the training env's step` with random actions, `plan.env_steps` steps per call."""
    batch = training_env(env, scenario_for(robots).stacked(env.sensor_size))
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    state = _block(jax.jit(batch.reset)(k_reset))
    # Drawn once outside the timed program, so the figure is the env's, not the RNG's.
    actions = jax.random.uniform(k_act, (plan.env_steps, robots, env.action_size), minval=-1.0, maxval=1.0)

    def rollout(state: Any, actions: jax.Array) -> Any:
        return jax.lax.scan(lambda s, a: (batch.step(s, a), None), state, actions)[0]

    compiled, compile_s = compile_aot(rollout, state, actions)
    t0 = time.perf_counter()
    state = _block(compiled(state, actions))
    first_call_s = time.perf_counter() - t0
    cpu0 = time.process_time()
    state, calls, elapsed = time_loop(lambda s: compiled(s, actions), state, plan.env_seconds)
    cores_busy = (time.process_time() - cpu0) / elapsed  # all of this process's threads
    return {
        "robots": robots,
        "scenario": scenario_for(robots).name,
        "steps_per_call": plan.env_steps,
        "compile_s": compile_s,
        "first_call_s": first_call_s,
        "calls": calls,
        "env_steps_per_s": robots * plan.env_steps * calls / elapsed,
        "cores_busy": cores_busy,
        "nonfinite_resets": float(jnp.sum(state.info["nonfinite_resets"])),
    }


# -- PPO ----------------------------------------------------------------------------


class PerLeafShufflePPO(PPO):
    """PPO's minibatch shuffle as it was until 2026-12-15: a `jax.random.permutation` (a sort) of
    every leaf of the data, where PPO now draws one order and gathers each leaf with it (the same
    minibatches, bit for bit: tests/test_ppo_shuffle.py). Kept to measure the change side by side."""

    def _minibatches(self, key: jax.Array, data: Any) -> Any:
        n = self.config.num_minibatches
        return jax.tree.map(lambda x: jax.random.permutation(key, x).reshape((n, -1) + x.shape[1:]), data)


def measure_ppo(
    plan: Plan, seed: int = 0, runs: int = 1, barrier: Any = None, per_leaf_shuffle: bool = False
) -> dict[str, Any]:
    """PPO training env-steps/s at `plan.ppo_robots` robots, and the time to its first update.

    Compiled as `runs.train_runs` does (a vmapped batch of `runs` runs: train.py's is one; a
    sweep's group, many; the paper's scenarios in turn, IV25 first), so the figure is what a
    training run sees between evaluations (evaluation excluded), summed over the runs.
    `barrier`: waited on after compiling, so processes measured together time the same seconds.
    `per_leaf_shuffle`: the PPO before one shuffle order per epoch (PerLeafShufflePPO).
    """
    t0 = time.perf_counter()
    order = pert.SCENARIO_NAMES[pert.SCENARIO_NAMES.index("IV25") :] + pert.SCENARIO_NAMES
    names = [order[i % len(order)] for i in range(runs)]
    configs = [TrainConfig(scenario=name, robots=plan.ppo_robots, seed=seed + i) for i, name in enumerate(names)]
    cfg = configs[0]
    algo = make_algo(cfg)
    if per_leaf_shuffle:
        algo = PerLeafShufflePPO(cfg.ppo, algo.env, cfg.eval_episodes, cfg.total_steps)
    construct_s = time.perf_counter() - t0
    stack = [c.make_scenario().stacked(algo.env.sensor_size) for c in configs]
    perts = jax.tree.map(lambda *xs: jnp.stack(xs), *stack)
    keys = jnp.stack([jax.random.PRNGKey(c.seed) for c in configs])
    t1 = time.perf_counter()
    ts = _block(jax.jit(jax.vmap(algo.init))(keys, perts))
    init_s = time.perf_counter() - t1
    train = jax.vmap(algo.train_updates, in_axes=(0, None))
    # The update count is a traced argument: every chunk length reuses this program.
    compiled, compile_s = compile_aot(train, ts, 1)
    t2 = time.perf_counter()
    ts, _ = _block(compiled(ts, 1))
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
        "per_leaf_shuffle": per_leaf_shuffle,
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
    queue.put(measure_ppo(plan, seed, barrier=barrier))


def measure_ppo_processes(plan: Plan, processes: int) -> dict[str, Any]:
    """One training run in each of `processes` processes at once (sweeps.run --backend processes):
    their summed env-steps/s, timed over the same seconds."""
    rows = _at_once(_ppo_worker, processes, plan)
    return {
        "robots": plan.ppo_robots,
        "processes": processes,
        "env_steps_per_s": sum(r["env_steps_per_s"] for r in rows),
        "cores_busy": sum(r["cores_busy"] for r in rows),
        "per_process_env_steps_per_s": [r["env_steps_per_s"] for r in rows],
    }


# -- profile ------------------------------------------------------------------------


def read_leaves(f: Callable[[Any], Any], x: Any) -> list[bool]:
    """For each leaf of `x`: does `f` read it (use it as an operand), not just pass it through?"""
    from jax.extend.core import Literal

    closed = jax.make_jaxpr(f)(x)
    used = {id(v) for eqn in closed.jaxpr.eqns for v in eqn.invars if not isinstance(v, Literal)}
    return [id(v) in used for v in closed.jaxpr.invars]


def nudger(f: Callable[[Any], Any], x: Any) -> Callable[[Any, jax.Array], Any]:
    """A function adding `1e-9 * i` to every floating leaf of `x` that `f` reads.

    A part timed alone in a loop does not produce the inputs it reads (IK alone does not
    move the arm, so the poses it reads never change): XLA would hoist it out of the loop
    as invariant and time nothing. Changing exactly those inputs each iteration keeps the
    part inside the loop at the cost of one add per input element.
    """
    leaves, treedef = jax.tree.flatten(x)
    mask = [r and jnp.issubdtype(leaf.dtype, jnp.floating) for r, leaf in zip(read_leaves(f, x), leaves)]

    def nudge(x: Any, i: jax.Array) -> Any:
        eps = 1e-9 * i.astype(jnp.float32)
        flat = jax.tree.leaves(x)
        return jax.tree.unflatten(
            treedef, [leaf + eps.astype(leaf.dtype) if m else leaf for leaf, m in zip(flat, mask)]
        )

    return nudge


RNG_LABEL = "random numbers alone (the key splits and uniform draws of batch step, env step, reset)"


def rng_draws(keys: jax.Array) -> jax.Array:
    """The threefry work one batch step does per robot, on its own: what env.step splits and
    draws (3-way split, 3 + 9 uniform noise draws), the training env's step's split and the reset's
    3-way split and block-pose draw (computed every step for every robot, used on reset)."""

    def one(key: jax.Array) -> jax.Array:
        k_batch, k_fresh = jax.random.split(key)
        k_next, k_act, k_obs = jax.random.split(k_batch, 3)
        _, k_block, k_obs0 = jax.random.split(k_fresh, 3)
        draws = (jax.random.uniform(k_act, (3,)).sum() + jax.random.uniform(k_obs, (9,)).sum()) * 1e-30
        draws = draws + (jax.random.uniform(k_block, (3,)).sum() + jax.random.uniform(k_obs0, (9,)).sum()) * 1e-30
        # Fold the draws into the carried key so none of them is dead code.
        return jax.random.fold_in(k_next, (draws > 1.0).astype(jnp.uint32))

    return jax.vmap(one)(keys)


def profile_parts(env: ReachEnv, plan: Plan, seed: int = 0) -> dict[str, Any]:
    """Milliseconds per batch step of each part of `the training env's step` at `plan.profile_robots`.

    Each part is vmapped over the robots and run `profile_steps` times inside one
    `fori_loop`, compiled on its own; the cost of the loop and the input nudge alone is
    subtracted.
    Parts compiled alone fuse differently than inside the full step, so they need not add
    up to it exactly; the "sum" rows show by how much.
    """
    n, steps = plan.profile_robots, plan.profile_steps
    m = env.mjx_model
    batch = training_env(env, scenario_for(n).stacked(env.sensor_size))
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    state = _block(jax.jit(batch.reset)(k_reset))
    action = jax.random.uniform(k_act, (n, env.action_size), minval=-1.0, maxval=1.0)
    # Timed from fresh episodes: MJX's smooth stages have no data-dependent branches, and
    # AutoReset computes the reset path every step, so warming up into mid-motion would
    # only cost another compile.
    data = state.pipeline_state
    target, target_yaw = state.info["target"], state.info["target_yaw"]

    # Both arms' parts are timed, whichever `env` steps: the kinematic arm (the default) and the
    # dynamic arm's physics stages, for the table of what each costs.
    kinematic, dynamic = (
        env if env.config.arm == arm else ReachEnv(dataclasses.replace(env.config, arm=arm))  # type: ignore[arg-type]
        for arm in ("kinematic", "dynamic")
    )

    def ik_step(d: mjx.Data, target: jax.Array, target_yaw: jax.Array) -> jax.Array:
        q = d.qpos[: env.ids.nq_arm]
        return q + ik_joint_step(env.config, env.ids.read(d), target, target_yaw, q, env.home_qpos, jnp)

    def ik_only(d: mjx.Data) -> mjx.Data:
        return d.replace(ctrl=jax.vmap(ik_step)(d, target, target_yaw))

    def ik(d: mjx.Data) -> mjx.Data:
        joint_targets = jax.vmap(ik_step)(d, target, target_yaw)
        return d.replace(ctrl=rate_limit(dynamic.config, env.mj_model, d.ctrl, joint_targets, jnp))

    no_error, unit_gain = jnp.zeros(pert.JOINTS), jnp.ones(pert.JOINTS)  # a clean robot's readings and gain

    def kinematic_arm(d: mjx.Data) -> mjx.Data:
        arm_step = lambda d, t, y: kinematic._arm_step(d, t, y, no_error, no_error, unit_gain)  # noqa: E731
        return jax.vmap(arm_step)(d, target, target_yaw)

    def stage(f: Callable[[Any, mjx.Data], mjx.Data]) -> Callable[[mjx.Data], mjx.Data]:
        return jax.vmap(lambda d: f(m, d))

    def physics(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: dynamic._physics_step(d, no_error))(d)

    def acceleration(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.fwd_acceleration(m, d))(d)

    def euler(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.euler(m, d.replace(qacc=d.qacc_smooth)))(d)

    def crb_factor(d: mjx.Data) -> mjx.Data:
        return jax.vmap(lambda d: mjx.factor_m(m, mjx.crb(m, d)))(d)

    # Issue 13: a base calibration error as model data (each robot its own body_pos, MuJoCo
    # Playground's domain-randomisation pattern) instead of BF's offset on the fingertip.
    base = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "base")
    body_pos = jnp.broadcast_to(m.body_pos, (n, *m.body_pos.shape)).at[:, base, :2].add(0.005)
    per_robot_model = m.tree_replace({"body_pos": body_pos})
    model_axes = jax.tree.map(lambda _: None, m).tree_replace({"body_pos": 0})

    def kinematics_batched_model(d: mjx.Data) -> mjx.Data:
        return jax.vmap(mjx.kinematics, in_axes=(model_axes, 0))(per_robot_model, d)

    # (key, label, function of the batched data) — stages in the order _physics_step runs them.
    data_parts: list[tuple[str, str, Callable[[mjx.Data], mjx.Data]]] = [
        ("physics.fwd_actuation", "mjx.fwd_actuation", stage(mjx.fwd_actuation)),
        ("physics.fwd_acceleration", "mjx.fwd_acceleration", acceleration),
        ("physics.euler", "mjx.euler", euler),
        ("physics.kinematics", "mjx.kinematics (in fwd_position)", stage(mjx.kinematics)),
        (
            "kinematics_batched_model",
            "mjx.kinematics on a per-robot model (base position as model data, not BF's offset)",
            kinematics_batched_model,
        ),
        ("physics.com_pos", "mjx.com_pos (in fwd_position)", stage(mjx.com_pos)),
        ("physics.camlight", "mjx.camlight (in fwd_position; 2 cameras, 2 lights)", stage(mjx.camlight)),
        ("physics.crb_factor_m", "mjx.crb + factor_m (in fwd_position)", crb_factor),
        (
            "physics.make_constraint",
            "mjx.make_constraint (in fwd_position; joint-limit rows)",
            stage(mjx.make_constraint),
        ),
        ("physics.transmission", "mjx.transmission (in fwd_position)", stage(mjx.transmission)),
        ("physics.fwd_position", "mjx.fwd_position (all of the above rows in it)", stage(mjx.fwd_position)),
        ("physics.fwd_velocity", "mjx.fwd_velocity", stage(mjx.fwd_velocity)),
        ("physics", "dynamic arm: physics step (ReachEnv._physics_step, all of the above)", physics),
        ("ik", "dynamic arm: IK + rate limit", ik),
        ("ik_only", "IK alone (one DLS step: Jacobian, 6x6 solve, null space; both arms)", ik_only),
        ("kinematic_arm", "kinematic arm step: IK + position law + mjx.kinematics (the default)", kinematic_arm),
    ]

    def timed(run: Callable[[Any], Any], carry: Any) -> tuple[float, float]:
        compiled, compile_s = compile_aot(run, carry)
        carry = _block(compiled(carry))
        _, calls, elapsed = time_loop(compiled, carry, plan.profile_seconds)
        return elapsed / calls / steps * 1e3, compile_s

    def loop(f: Callable[[Any], Any], nudge: Callable[[Any, jax.Array], Any]) -> Callable[[Any], Any]:
        return lambda x: jax.lax.fori_loop(0, steps, lambda i, x: f(nudge(x, i)), x)

    def wanted(key: str) -> bool:
        return plan.profile_only is None or key in plan.profile_only

    def nothing(x: Any) -> Any:
        return x

    keys = jax.random.split(k_act, n)
    rows: dict[str, dict[str, Any]] = {}
    overheads = []
    for key, label, f, carry in [(k, lb, f, data) for k, lb, f in data_parts] + [("rng", RNG_LABEL, rng_draws, keys)]:
        if not wanted(key):
            continue
        nudge = nudger(f, carry)
        base_ms, _ = timed(loop(nothing, nudge), carry)  # the loop and the nudge alone
        ms, compile_s = timed(loop(f, nudge), carry)
        overheads.append(base_ms)
        rows[key] = {"label": label, "ms_per_step": max(ms - base_ms, 0.0), "compile_s": compile_s}
    # ReachEnv.step carries fewer info/metrics fields than the wrappers add: its own state. The
    # batch-wide in_use flags, as RobotBatch passes them (per-robot flags would run every branch).
    perts = scenario_for(n).stacked(env.sensor_size)
    in_use = pert.in_use(perts)
    env_step = jax.vmap(lambda s, a: env.step(s, a, in_use))
    env_state = (
        jax.jit(jax.vmap(lambda k, p: env.reset_perturbed(k, p, in_use=in_use)))(jax.random.split(k_reset, n), perts)
        if wanted("env_step")
        else None
    )
    for key, label, f, carry in (
        (
            "env_step",
            "env step (vmap ReachEnv.step: IK, physics, observation, reward)",
            lambda s: env_step(s, action),
            env_state,
        ),
        (
            "batch_step",
            "batch step (the training env's step: + auto-reset, finite checks)",
            lambda s: batch.step(s, action),
            state,
        ),
    ):
        if not wanted(key):
            continue
        ms, compile_s = timed(lambda s, f=f: jax.lax.fori_loop(0, steps, lambda _, s: f(s), s), carry)
        rows[key] = {"label": label, "ms_per_step": ms, "compile_s": compile_s}

    def ms(*keys: str) -> list[float] | None:
        return [rows[k]["ms_per_step"] for k in keys] if all(k in rows for k in keys) else None

    physics_stages = [f"physics.{k}" for k in ("fwd_actuation", "fwd_acceleration", "euler")]
    physics_stages += ["physics.fwd_position", "physics.fwd_velocity"]
    position_stages = ("kinematics", "com_pos", "camlight", "crb_factor_m", "make_constraint", "transmission")
    sums = {
        "physics.sum_of_stages": ms(*physics_stages),
        "physics.fwd_position.sum_of_stages": ms(*[f"physics.{k}" for k in position_stages]),
    }
    derived = {k: sum(v) for k, v in sums.items() if v is not None}
    arm_parts = ("kinematic_arm",) if env.config.arm == "kinematic" else ("physics", "ik")
    if (x := ms("env_step", *arm_parts)) is not None:
        derived["task_rest"] = max(x[0] - sum(x[1:]), 0.0)
    if (x := ms("batch_step", "env_step")) is not None:
        derived["auto_reset"] = max(x[0] - x[1], 0.0)
    total = rows["batch_step"]["ms_per_step"] if "batch_step" in rows else None
    for row in rows.values():
        row["share_of_batch_step"] = row["ms_per_step"] / total if total else None
        row["env_steps_per_s_if_alone"] = n / (row["ms_per_step"] * 1e-3) if row["ms_per_step"] > 0 else None
    return {
        "robots": n,
        "arm": env.config.arm,
        "steps_per_call": steps,
        "loop_overhead_ms_per_step": max(overheads, default=0.0),
        "parts": rows,
        "derived_ms_per_step": derived,
        "derived_share_of_batch_step": {k: v / total if total else None for k, v in derived.items()},
    }


# -- the run ------------------------------------------------------------------------


def run(plan: Plan, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Every measurement of one benchmark run, as a JSON-able dict."""
    t_start = time.perf_counter()
    result: dict[str, Any] = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cores": cpu_cores(),
            "jax_backend": jax.default_backend(),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "versions": versions(),
        "plan": dataclasses.asdict(plan),
    }
    # C MuJoCo and PyBullet first, before JAX has compiled anything or started its threads.
    log("C MuJoCo ...")
    result["cmujoco"] = cmj = measure_cmujoco(plan)
    log("PyBullet ...")
    result["pybullet"] = pyb = measure_pybullet(plan)

    env = ReachEnv()
    result["mjx_env"] = []
    for n in plan.env_robots:
        log(f"MJX reach env, {n} robots ...")
        row = measure_env(env, n, plan)
        row["fraction_of_cmujoco_limit"] = row["env_steps_per_s"] / cmj["limit_steps_per_s"]
        row["fraction_of_cmujoco_multiprocess"] = row["env_steps_per_s"] / cmj["multiprocess_steps_per_s"]
        if isinstance(pyb, dict):
            row["x_pybullet_step_only"] = row["env_steps_per_s"] / pyb["step_only_steps_per_s"]
            row["x_pybullet_with_episodes"] = row["env_steps_per_s"] / pyb["env_steps_per_s"]
        result["mjx_env"].append(row)

    result["arms"] = []
    for arm in ("kinematic", "dynamic"):
        log(f"MJX reach env, {plan.arm_robots} robots, {arm} arm ...")
        row = measure_env(ReachEnv(ReachConfig(arm=arm)), plan.arm_robots, plan)  # type: ignore[arg-type]
        result["arms"].append({"arm": arm, **row})
    kin, dyn = (a["env_steps_per_s"] for a in result["arms"])
    result["arms_kinematic_vs_dynamic"] = kin / dyn

    if plan.ppo:
        log(f"PPO, {plan.ppo_robots} robots ...")
        result["ppo"] = ppo = measure_ppo(plan)
        ppo["fraction_of_cmujoco_limit"] = ppo["env_steps_per_s"] / cmj["limit_steps_per_s"]
        env_same = [r for r in result["mjx_env"] if r["robots"] == plan.ppo_robots]
        if env_same:
            ppo["fraction_of_env_rate"] = ppo["env_steps_per_s"] / env_same[0]["env_steps_per_s"]
        if plan.ppo_batched_runs > 1:
            log(f"PPO, {plan.ppo_robots} robots x {plan.ppo_batched_runs} runs in one program ...")
            result["ppo_batched"] = measure_ppo(plan, runs=plan.ppo_batched_runs)
        if plan.ppo_before:
            log("PPO as before one shuffle order per epoch (a permutation per leaf), 1 run and batched ...")
            result["ppo_before"] = [measure_ppo(plan, per_leaf_shuffle=True)]
            if plan.ppo_batched_runs > 1:
                result["ppo_before"].append(measure_ppo(plan, runs=plan.ppo_batched_runs, per_leaf_shuffle=True))
        if plan.ppo_processes and cpu_cores() > 1:
            log(f"PPO, {plan.ppo_robots} robots, one run in each of {cpu_cores()} processes at once ...")
            result["ppo_processes"] = measure_ppo_processes(plan, cpu_cores())
    else:
        result["ppo"] = SKIPPED_PPO

    log(f"profile, {plan.profile_robots} robots ...")
    # The default (kinematic) arm's step in parts, and the dynamic arm's physics stages beside them.
    result["profile"] = profile_parts(ReachEnv(), plan)

    ref_rows = [r for r in result["mjx_env"] if r["robots"] == 1024] or result["mjx_env"][-1:]
    ref = ref_rows[0]
    ratios: dict[str, Any] = {
        "robots": ref["robots"],
        "mjx_env_steps_per_s": ref["env_steps_per_s"],
        "vs_cmujoco_limit": ref["fraction_of_cmujoco_limit"],
        "vs_cmujoco_multiprocess": ref["fraction_of_cmujoco_multiprocess"],
        "target_vs_cmujoco_limit": TARGET_VS_CMUJOCO,
        "cmujoco_limit_reached": ref["fraction_of_cmujoco_limit"] >= TARGET_VS_CMUJOCO,
        # The same work: the kinematic arm's step against C MuJoCo's kinematics + Jacobian + solve.
        "vs_cmujoco_kinematic_limit": ref["env_steps_per_s"] / cmj["kinematic_limit_steps_per_s"],
        "target_vs_pybullet": TARGET_VS_PYBULLET,
    }
    if isinstance(pyb, dict):
        ratios["vs_pybullet_step_only"] = ref["x_pybullet_step_only"]
        ratios["vs_pybullet_with_episodes"] = ref["x_pybullet_with_episodes"]
        ratios["pybullet_target_reached"] = ref["x_pybullet_step_only"] >= TARGET_VS_PYBULLET
    else:
        ratios["vs_pybullet_step_only"] = SKIPPED_PYBULLET
    result["ratios"] = ratios
    result["wall_s"] = time.perf_counter() - t_start
    return result


# -- Markdown -----------------------------------------------------------------------


def _n(x: float) -> str:
    return f"{x:,.0f}"


def _robots(n: int) -> str:
    return f"{n:,} robot" + ("" if n == 1 else "s")


def to_markdown(r: dict[str, Any]) -> str:
    """The benchmark as Markdown tables."""
    cmj, pyb, ppo, prof, rat = r["cmujoco"], r["pybullet"], r["ppo"], r["profile"], r["ratios"]
    v = r["versions"]
    lines = [
        f"Benchmark {r['date']}: {r['machine']['cores']} cores ({r['machine']['processor']}), "
        f"jax {v['jax']}, mujoco {v['mujoco']}, mujoco-mjx {v['mujoco-mjx']}; load average at start "
        f"{', '.join(f'{x:.1f}' for x in r['machine']['load_average_at_start'] or [])}; run took {r['wall_s']:.0f} s.",
        "",
        "| what | env-steps/s | compile s | cores busy | vs C-MuJoCo limit | vs PyBullet (step only) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    limit = cmj["limit_steps_per_s"]

    def row(what: str, rate: float | str, compile_s: float | None = None, busy: float | None = None) -> None:
        if isinstance(rate, str):  # a skipped section
            lines.append(f"| {what} | {rate} | - | - | - | - |")
            return
        pb = f"{rate / pyb['step_only_steps_per_s']:.1f}x" if isinstance(pyb, dict) else "-"
        comp = f"{compile_s:.1f}" if compile_s is not None else "-"
        cores = f"{busy:.2f}" if busy is not None else "-"
        lines.append(f"| {what} | {_n(rate)} | {comp} | {cores} | {100 * rate / limit:.1f} % | {pb} |")

    for e in r["mjx_env"]:
        row(
            f"MJX reach env, {_robots(e['robots'])} ({e['scenario']})",
            e["env_steps_per_s"],
            e["compile_s"],
            e["cores_busy"],
        )
    for a in r.get("arms", []):
        row(
            f"MJX reach env, {_robots(a['robots'])}, `--arm {a['arm']}`",
            a["env_steps_per_s"],
            a["compile_s"],
            a["cores_busy"],
        )
    if isinstance(ppo, dict):
        what = f"PPO training, {_robots(ppo['robots'])} ({ppo['scenario']})"
        row(what, ppo["env_steps_per_s"], ppo["compile_s"], ppo["cores_busy"])
        if "ppo_batched" in r:
            b = r["ppo_batched"]
            what = f"PPO training, {_robots(b['robots'])} x {b['runs']} runs in one program ({b['scenario']})"
            row(what, b["env_steps_per_s"], b["compile_s"], b["cores_busy"])
        for b in r.get("ppo_before", []):
            runs = "" if b["runs"] == 1 else f" x {b['runs']} runs in one program"
            what = f"PPO training, {_robots(b['robots'])}{runs}, before: a permutation per leaf"
            row(what, b["env_steps_per_s"], b["compile_s"], b["cores_busy"])
        if "ppo_processes" in r:
            pp = r["ppo_processes"]
            what = f"PPO training, {_robots(pp['robots'])}, 1 run in each of {pp['processes']} processes at once"
            row(what, pp["env_steps_per_s"], busy=pp["cores_busy"])
    else:
        row("PPO training", ppo)
    row("C MuJoCo mj_step, 1 thread", cmj["single_thread_steps_per_s"], busy=1.0)
    row(f"**C MuJoCo limit** (1 thread x {cmj['cores']} cores)", limit)
    row(f"C MuJoCo mj_step, {cmj['cores']} processes at once (measured)", cmj["multiprocess_steps_per_s"])
    if cmj.get("rollout_single_thread_steps_per_s"):
        row(
            "C MuJoCo mujoco.rollout (stepping loop in C), 1 thread", cmj["rollout_single_thread_steps_per_s"], busy=1.0
        )
    if "kinematic_single_thread_steps_per_s" in cmj:
        row(
            "C MuJoCo, the kinematic arm's work (mj_kinematics + mj_jacSite + 6x6 Cholesky solve), 1 thread",
            cmj["kinematic_single_thread_steps_per_s"],
            busy=1.0,
        )
        row(f"**C MuJoCo kinematic limit** (1 thread x {cmj['cores']} cores)", cmj["kinematic_limit_steps_per_s"])
        twin = "C-MuJoCo twin env (MujocoReach: the same work, task math in numpy), 1 thread"
        row(twin, cmj["twin_single_thread_steps_per_s"], busy=1.0)
    if isinstance(pyb, dict):
        row("PyBullet KukaGymEnv, 1 process, step() only", pyb["step_only_steps_per_s"], busy=1.0)
        what = f"PyBullet KukaGymEnv, 1 process, with resets + scripted grasps ({pyb['episodes_ended']} episodes ended)"
        row(what, pyb["env_steps_per_s"], busy=1.0)
    else:
        row("PyBullet KukaGymEnv", pyb)
    lines.append("")
    if "arms_kinematic_vs_dynamic" in r:
        lines += [f"Kinematic arm vs dynamic arm, side by side: **{r['arms_kinematic_vs_dynamic']:.2f}x**.", ""]
    if isinstance(ppo, dict):
        gains = [
            f"{r[k][n]} {what} vs 1 run in one: **{r[k]['env_steps_per_s'] / ppo['env_steps_per_s']:.2f}x**"
            for k, n, what in (("ppo_batched", "runs", "runs batched"), ("ppo_processes", "processes", "processes"))
            if k in r
        ]
        for b in r.get("ppo_before", []):
            now = ppo if b["runs"] == 1 else r["ppo_batched"]
            speedup = now["env_steps_per_s"] / b["env_steps_per_s"]
            gains.append(f"{b['runs']} run(s), now vs before (one shuffle order per epoch): **{speedup:.2f}x**")
        if gains:
            lines += [f"PPO training, side by side: {'; '.join(gains)}.", ""]
    if isinstance(ppo, dict):
        share = (
            f"; {100 * ppo['fraction_of_env_rate']:.0f} % of the bare env rate" if "fraction_of_env_rate" in ppo else ""
        )
        lines += [
            f"PPO: time to the first training step {ppo['time_to_first_update_s']:.1f} s (construct "
            f"{ppo['construct_s']:.1f} + init {ppo['init_s']:.1f} + compile {ppo['compile_s']:.1f} + first update "
            f"{ppo['first_update_s']:.1f}); {ppo['steps_per_update']:,} env steps per update, evaluation "
            f"excluded{share}.",
            "",
        ]
    pb_text = (
        f"**{rat['vs_pybullet_step_only']:.1f}x** step() only, {rat['vs_pybullet_with_episodes']:.1f}x with "
        f"episodes (target {rat['target_vs_pybullet']:.0f}x)"
        if isinstance(pyb, dict)
        else SKIPPED_PYBULLET
    )
    lines += [
        f"Ratios at {_robots(rat['robots'])}: MJX / C-MuJoCo limit = **{100 * rat['vs_cmujoco_limit']:.1f} %** "
        f"(target {100 * rat['target_vs_cmujoco_limit']:.0f} %; {100 * rat['vs_cmujoco_multiprocess']:.1f} % of the "
        f"measured multi-process rate); MJX / C-MuJoCo kinematic limit (the same work) = "
        f"**{100 * rat['vs_cmujoco_kinematic_limit']:.1f} %**; MJX / PyBullet single process = {pb_text}.",
        "",
        f"Where the time goes at {_robots(prof['robots'])}, {prof.get('arm', 'kinematic')} arm (each part compiled "
        f"alone, {prof['steps_per_call']} steps per call; loop overhead "
        f"{prof['loop_overhead_ms_per_step']:.2f} ms/step subtracted):",
        "",
        "| part | ms per batch step | share of batch step | env-steps/s if alone |",
        "|---|---:|---:|---:|",
    ]

    def pct(x: float | None) -> str:
        return f"{100 * x:.0f} %" if x is not None else "-"

    for row in prof["parts"].values():
        alone = _n(row["env_steps_per_s_if_alone"]) if row["env_steps_per_s_if_alone"] else "-"
        lines.append(f"| {row['label']} | {row['ms_per_step']:.2f} | {pct(row['share_of_batch_step'])} | {alone} |")
    labels = {
        "physics.sum_of_stages": "sum of the 5 physics stages timed alone",
        "physics.fwd_position.sum_of_stages": "sum of the fwd_position stages timed alone",
        "task_rest": "rest of env step (observation, reward, perturbation noise) = env - "
        + ("kinematic arm step" if prof.get("arm", "kinematic") == "kinematic" else "physics - IK"),
        "auto_reset": "auto-reset and finite checks = batch - env",
    }
    for key, ms in prof["derived_ms_per_step"].items():
        lines.append(f"| {labels[key]} | {ms:.2f} | {pct(prof['derived_share_of_batch_step'][key])} | - |")
    return "\n".join(lines) + "\n"


def write(result: dict[str, Any], out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    json_path, md_path = (out / name for name in OUTPUTS)
    write_atomic(json_path, json.dumps(result, indent=2) + "\n")
    write_atomic(md_path, to_markdown(result))
    return json_path, md_path


def check_out(out: Path) -> None:
    """`out` can hold bench.json and bench.md (replacing an earlier run's): a RunError otherwise,
    before minutes of measurements."""
    check_writable_dir(out, "--out")
    if out.is_dir():
        for name in OUTPUTS:
            check_writable_file(out / name, "--out", overwrite=True)


def main(argv: list[str] | None = None) -> int:
    """python -m kuka_mjx.bench; Ctrl-C or SIGTERM: exit 130 and one line on stderr (kuka_mjx.stop)."""
    return stop.command("python -m kuka_mjx.bench", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    parser = cli.Parser(prog="python -m kuka_mjx.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_results"), help="folder for bench.json and bench.md")
    parser.add_argument("--quick", action="store_true", help="small sizes and short timings (a smoke test)")
    args = parser.parse_args(argv)
    try:
        check_out(args.out)
    except RunError as e:
        parser.error(str(e))
    plan = Plan.quick() if args.quick else Plan()
    result = run(plan, log=lambda s: print(s, file=sys.stderr, flush=True))
    print(to_markdown(result))  # first: a failed write below (a full disk) still leaves the tables
    try:
        json_path, md_path = write(result, args.out)
    except OSError as e:
        parser.exit(2, f"{parser.prog}: error: cannot write {e.filename or args.out} ({e.strerror or e})\n")
    print(f"wrote {json_path} and {md_path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
