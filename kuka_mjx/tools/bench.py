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

This module is the run and the command; the plan is in bench_plan, the shared timing tools in
bench_timing, the measurements in bench_reference (C MuJoCo, PyBullet), bench_mjx (the env and its
profile) and bench_ppo, the Markdown in bench_report.
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

from kuka_mjx import cli, stop
from kuka_mjx.envs.reach import ReachConfig, ReachEnv
from kuka_mjx.runs.config import RunError
from kuka_mjx.runs.rundir import check_writable_dir, check_writable_file, write_atomic
from kuka_mjx.tools.bench_mjx import RNG_LABEL, measure_env, nudger, profile_parts, read_leaves, rng_draws
from kuka_mjx.tools.bench_plan import (
    SKIPPED_PPO,
    SKIPPED_PYBULLET,
    TARGET_VS_CMUJOCO,
    TARGET_VS_PYBULLET,
    Plan,
    scenario_for,
)
from kuka_mjx.tools.bench_ppo import measure_ppo, measure_ppo_processes
from kuka_mjx.tools.bench_reference import (
    cmujoco_kinematic_rate,
    cmujoco_multiprocess_rate,
    cmujoco_rate,
    cmujoco_rollout_rate,
    load_kuka_gym_env,
    measure_cmujoco,
    measure_pybullet,
    twin_rate,
)
from kuka_mjx.tools.bench_report import to_markdown
from kuka_mjx.tools.bench_timing import compile_aot, cpu_cores, time_loop

# The benchmark's names in one place, as before it was split into the bench_* modules: callers and
# tests use kuka_mjx.tools.bench.<name>, and `main` looks `run` up here (a test stubs it).
__all__ = [
    "Plan",
    "TARGET_VS_PYBULLET",
    "TARGET_VS_CMUJOCO",
    "SKIPPED_PYBULLET",
    "SKIPPED_PPO",
    "scenario_for",
    "cpu_cores",
    "time_loop",
    "compile_aot",
    "cmujoco_rate",
    "cmujoco_rollout_rate",
    "cmujoco_kinematic_rate",
    "twin_rate",
    "cmujoco_multiprocess_rate",
    "measure_cmujoco",
    "load_kuka_gym_env",
    "measure_pybullet",
    "measure_env",
    "read_leaves",
    "nudger",
    "RNG_LABEL",
    "rng_draws",
    "profile_parts",
    "measure_ppo",
    "measure_ppo_processes",
    "to_markdown",
    "PACKAGES",
    "OUTPUTS",
    "versions",
    "run",
    "write",
    "check_out",
    "main",
]

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "numpy", "pybullet", "gym")
OUTPUTS = ("bench.json", "bench.md")  # what --out receives


def versions() -> dict[str, str | None]:
    """The installed version of each of PACKAGES; None where one is not installed."""
    out: dict[str, str | None] = {}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = None
    return out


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


# -- output and the command ---------------------------------------------------------


def write(result: dict[str, Any], out: Path) -> tuple[Path, Path]:
    """`result` as out/bench.json and out/bench.md (each written atomically): their paths."""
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
