"""The references the MJX env is compared to: C MuJoCo on the same MJCF (`mj_step`, `mujoco.rollout`,
the kinematic arm's work, the C-MuJoCo twin env) and PyBullet's own KukaGymEnv.

Measured first in a run (kuka_mjx.tools.bench.run), before JAX has compiled anything or started
its threads."""

from __future__ import annotations

import contextlib
import gc
import importlib
import importlib.util
import io
import random
import sys
import time
import types
import warnings
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from kuka_mjx.envs.mujoco_reach import MujocoReach
from kuka_mjx.envs.reach import ASSET, load_model
from kuka_mjx.tools.bench_plan import SKIPPED_PYBULLET, Plan
from kuka_mjx.tools.bench_timing import at_once, cpu_cores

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


def _cmujoco_worker(barrier: Any, queue: Any, seconds: float, seed: int) -> None:
    """One process of `cmujoco_multiprocess_rate`: its (steps, seconds), timed from the barrier."""
    # Everything is imported before the barrier, so all processes step at the same time.
    barrier.wait()
    queue.put(cmujoco_rate(seconds, seed))


def cmujoco_multiprocess_rate(processes: int, seconds: float) -> float:
    """Total mj_step/s of `processes` processes stepping at once (checks the x cores assumption)."""
    return sum(steps / elapsed for steps, elapsed in at_once(_cmujoco_worker, processes, seconds))


def measure_cmujoco(plan: Plan) -> dict[str, Any]:
    """The C MuJoCo section of a run: one thread, the limit (x cores), processes at once, rollout,
    the kinematic arm's work and the C-MuJoCo twin env."""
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
