"""How the arm moves: PyBullet's measured joint response, and a scripted reach over 20 block poses.

    python -m kuka_mjx.tools.arm_probe                    # the 20-pose reach on every arm option
    python -m kuka_mjx.tools.arm_probe --pybullet FILE    # re-measure PyBullet's response (needs .[compare])

The reach probe drives the Cartesian target straight at the block's centre (an action of
(block - target) / max_step, clipped: the target stops there, no wind-up) on the plain
C-MuJoCo twin, and counts control steps until success, for blocks on a 4 x 5 grid over the
sampling range, long side across x (yaw pi/2, the slowest to reach). The same probe on the
original PyBullet arm took a median 516 and at most 591 steps (the far corner 0.67, 0.20).

The PyBullet measurement drives the released kuka.py's arm (kuka_with_gripper2.sdf, POSITION_CONTROL
with force 200, maxVelocity 0.35, positionGain 0.3, velocityGain 1, 240 Hz, gravity on), jumps
every joint's target by 0.5, 0.05, 0.005 and 0.0005 rad from its start pose and records the angles
step by step: the fixture tests/envs/test_arm.py checks `envs.reach.position_control` against.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kuka_mjx.envs.mujoco_reach import MujocoReach
from kuka_mjx.envs.reach import JOINT_SPEEDS, ReachConfig

BLOCK_X = (0.55, 0.59, 0.63, 0.67)
BLOCK_Y = (0.0, 0.05, 0.10, 0.15, 0.20)
# The released kuka.py's start pose and motor settings.
KUKA_PY_JOINTS = (0.006418, 0.413184, -0.011401, -1.589317, 0.005379, 1.137684, -0.006539)
KUKA_PY_MOTOR = {"force": 200.0, "maxVelocity": 0.35, "positionGain": 0.3, "velocityGain": 1.0}
JUMPS = (0.5, 0.05, 0.005, 0.0005)


def reach_steps(
    config: ReachConfig, poses: Sequence[tuple[float, float]] | None = None
) -> dict[tuple[float, float], int | None]:
    """Control steps the scripted reach needs for each block (x, y) (None: not within the episode);
    by default the 4 x 5 grid."""
    env = MujocoReach(config)
    out: dict[tuple[float, float], int | None] = {}
    for x, y in poses or [(x, y) for x in BLOCK_X for y in BLOCK_Y]:
        env.reset(block_pos=(x, y, config.block_z), block_yaw=np.pi / 2)
        steps = None
        for t in range(1, config.max_episode_steps + 1):
            action = np.clip((env.block_pos - env.target) / config.max_step, -1.0, 1.0)
            *_, done, info = env.step(np.append(action, 0.0))
            if done:
                steps = t if info["success"] else None
                break
        out[(x, y)] = steps
    return out


def arm_options() -> dict[str, ReachConfig]:
    """Every arm option of the task, by its train.py flags."""
    return {
        f"--arm {arm} --joint-speed {speed}": ReachConfig(arm=arm, max_joint_speed=JOINT_SPEEDS[speed])  # type: ignore[arg-type]
        for arm in ("kinematic", "dynamic")
        for speed in ("original", "rated")
    }


def probe_table() -> str:
    """Markdown: success, median and far-corner steps of the scripted reach per arm option."""
    lines = ["| arm | success | median steps | max steps | far corner (0.67, 0.20) |", "|---|---|---|---|---|"]
    lines.append("| original PyBullet kuka.py (measured in PyBullet) | 20/20 | 516 | 591 | 591 |")
    for name, cfg in arm_options().items():
        steps = reach_steps(cfg)
        done = [s for s in steps.values() if s is not None]
        corner = steps[(BLOCK_X[-1], BLOCK_Y[-1])]
        lines.append(
            f"| `{name}` | {len(done)}/{len(steps)} | {np.median(done):.0f} | {max(done)} | {corner or 'not reached'} |"
        )
    return "\n".join(lines)


def pybullet_response(out: Path) -> None:
    """Measure the original arm's joint response to target jumps in PyBullet and write it as JSON."""
    import pybullet as p
    import pybullet_data

    p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath())
    p.setTimeStep(1 / 240)
    p.setGravity(0, 0, -10)
    kuka = p.loadSDF("kuka_iiwa/kuka_with_gripper2.sdf")[0]

    def drive(targets: Any, steps: int) -> np.ndarray:
        rows = []
        for _ in range(steps):
            for j in range(7):
                p.setJointMotorControl2(
                    kuka, j, p.POSITION_CONTROL, targetPosition=float(targets[j]), targetVelocity=0, **KUKA_PY_MOTOR
                )
            p.stepSimulation()
            rows.append([p.getJointState(kuka, j)[0] for j in range(7)])
        return np.array(rows)

    signs = np.array([1, -1, 1, 1, -1, 1, -1], float)  # both directions, all joints at once
    records = []
    for jump in JUMPS:
        for j in range(7):
            p.resetJointState(kuka, j, KUKA_PY_JOINTS[j])
        drive(KUKA_PY_JOINTS, 240)  # settle at the start pose under gravity
        start = np.array([p.getJointState(kuka, j)[0] for j in range(7)])
        target = start + signs * jump
        records.append(
            {"jump": jump, "start": start.tolist(), "target": target.tolist(), "angles": drive(target, 60).tolist()}
        )
    meta = {"pybullet_api": p.getAPIVersion(), "time_step": 1 / 240, "motor": KUKA_PY_MOTOR, "gravity": -10}
    p.disconnect()
    out.write_text(json.dumps({"meta": meta, "responses": records}))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="kuka_mjx.tools.arm_probe", description=__doc__.split("\n")[0])
    parser.add_argument("--pybullet", type=Path, metavar="FILE", help="measure PyBullet's joint response into FILE")
    args = parser.parse_args(argv)
    if args.pybullet:
        pybullet_response(args.pybullet)
        print(f"wrote {args.pybullet}")
    else:
        print(probe_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
