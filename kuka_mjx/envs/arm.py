"""The arm's kinematics and motion law, written once over an array module `xp` (jnp in MJX, np in
the C-MuJoCo twin kuka_mjx.envs.mujoco_reach).

`ik_joint_step` is one damped-least-squares step towards a fingertip target with the gripper down;
`believed_pose` / `true_fingertip` move the poses read at the encoder readings to other joint
angles (the encoder errors EF/EV); `position_control` (the kinematic arm, PyBullet's law) and
`rate_limit` (the dynamic arm's servo targets) cap how fast the joints follow. Each reads its
gains and caps from the task's `ReachConfig`.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from kuka_mjx.envs import ik
from kuka_mjx.envs.reach_config import ReachConfig

# Gripper pointing straight down with zero yaw: a half turn about the world y axis.
GRIPPER_DOWN = np.diag([-1.0, 1.0, -1.0])


def ik_joint_step(
    config: ReachConfig, s: dict[str, Any], target: Any, target_yaw: Any, q: Any, q_rest: Any, xp: Any
) -> Any:
    """One DLS step moving the fingertip to `target`, gripper down at `target_yaw`."""
    jac = ik.site_jacobian(s["fingertip_pos"], s["joint_anchor"], s["joint_axis"], xp)
    rot_target = ik.yaw_rotation(target_yaw, xp) @ GRIPPER_DOWN
    error = xp.concatenate([target - s["fingertip_pos"], ik.orientation_error(s["fingertip_rot"], rot_target, xp)])
    return ik.dls_step(jac, error, q, q_rest, config.ik_damping, config.ik_nullspace_gain, xp)


def believed_pose(s: dict[str, Any], delta: Any, xp: Any, frames: bool = True) -> dict[str, Any]:
    """The poses of `s` (SceneIds.read at joint angles q) at q + `delta`.

    A change of joint i turns everything beyond it about joint i's axis through its anchor. Applied
    from the last joint to the first, each turn uses an axis that the later ones did not move, so the
    result is the forward kinematics at q + delta exactly (tests/envs/test_parity.py checks it against
    mj_kinematics), at the cost of 7 small rotations instead of a kinematics pass. Each turn is
    written v + (R - I) v (Rodrigues): with delta = 0 every pose comes back bit for bit.
    `frames=False` moves the joint chain and the fingertip point only (what the reward needs).
    """
    if xp is np and not np.any(delta):  # the identity (bit for bit, above) without its turns: the C twin's clean arm
        return dict(s)
    n = delta.shape[0]
    anchor, axis = s["joint_anchor"], s["joint_axis"]
    sites = [s["gripper_pos"], s["fingertip_pos"]] if frames else [s["fingertip_pos"]]
    points = xp.concatenate([anchor, xp.stack(sites)])  # anchors, then the site points
    # Directions: the joint axes and the columns of the two site frames, as rows.
    dirs = xp.concatenate([axis, s["gripper_rot"].T, s["fingertip_rot"].T]) if frames else axis
    index_p = np.concatenate([np.arange(n), [n] * len(sites)])  # beyond joint i: anchors j > i, the sites
    index_d = np.concatenate([np.arange(n), [n] * (dirs.shape[0] - n)])
    for i in reversed(range(n)):
        k, a = dirs[i], points[i]
        sin, one_minus_cos = xp.sin(delta[i]), 1.0 - xp.cos(delta[i])

        def turn(v: Any, k: Any = k, sin: Any = sin, one_minus_cos: Any = one_minus_cos) -> Any:
            kv = xp.cross(k[None], v)
            return sin * kv + one_minus_cos * xp.cross(k[None], kv)

        points = points + xp.where((index_p > i)[:, None], turn(points - a[None]), 0.0)
        dirs = dirs + xp.where((index_d > i)[:, None], turn(dirs), 0.0)
    out = {**s, "joint_anchor": points[:n], "joint_axis": dirs[:n], "fingertip_pos": points[-1]}
    if frames:
        out.update(gripper_pos=points[n], gripper_rot=dirs[n : n + 3].T, fingertip_rot=dirs[n + 3 :].T)
    return out


def true_fingertip(s: dict[str, Any], encoder_error: Any, xp: Any) -> Any:
    """Where the fingertip is at the true joint angles, from the poses of the readings (`s`: true
    angles + `encoder_error`); the base offset (BF) is added by the caller.

    A robot without encoder error takes its believed fingertip as it is (a select, not the
    rotations' exact identity: XLA then compiles the reward as before, to the bit).
    """
    # believed_pose's chain for one point: turning about joint i never moves joints before i, so each
    # turn uses the axis and anchor as read (7 small steps on one point, not on the whole chain).
    sin, one_minus_cos = xp.sin(-encoder_error), 1.0 - xp.cos(encoder_error)
    tip = s["fingertip_pos"]
    for i in reversed(range(encoder_error.shape[0])):
        k = s["joint_axis"][i]
        kv = xp.cross(k, tip - s["joint_anchor"][i])
        tip = tip + sin[i] * kv + one_minus_cos[i] * xp.cross(k, kv)
    return xp.where(xp.all(encoder_error == 0), s["fingertip_pos"], tip)


def position_control(config: ReachConfig, model: mujoco.MjModel, q: Any, error: Any, xp: Any) -> Any:
    """The kinematic arm's joint angles one step later: PyBullet's position control.

    Every joint closes `position_gain` of its `error` (target minus angle), by at most
    max_joint_speed x the time step, each joint capped on its own, within the joint limits
    (tests/data/pybullet_position_control.json is PyBullet's measured response it reproduces).
    """
    max_delta = xp.asarray(config.max_joint_speed) * model.opt.timestep
    dq = xp.clip(config.position_gain * error, -max_delta, max_delta)
    return xp.clip(q + dq, model.jnt_range[:, 0], model.jnt_range[:, 1])


def rate_limit(config: ReachConfig, model: mujoco.MjModel, ctrl: Any, q_target: Any, xp: Any) -> Any:
    """Move the joint targets towards `q_target` no faster than max_joint_speed.

    The whole step is scaled down together (not clipped joint by joint), so the fingertip
    keeps heading where IK sent it even while the speed cap holds it back.
    """
    max_delta = xp.asarray(config.max_joint_speed) * model.opt.timestep
    delta = q_target - ctrl
    scale = xp.minimum(1.0, 1.0 / (xp.max(xp.abs(delta) / max_delta) + 1e-12))
    new = ctrl + scale * delta
    return xp.clip(new, model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
