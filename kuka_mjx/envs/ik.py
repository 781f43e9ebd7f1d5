"""Differential inverse kinematics in jnp: Cartesian fingertip targets to joint targets.

One damped-least-squares step on the fingertip's 6-D Jacobian (position + orientation),
with the left-over redundancy of the 7-joint arm spent pulling towards a rest pose.
Everything here works on plain arrays, so MJX (jnp) and C MuJoCo (numpy through
`xp=np`) share one implementation.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp


def site_jacobian(site_pos: Any, joint_anchor: Any, joint_axis: Any, xp: Any = jnp) -> Any:
    """6 x nj Jacobian of a point on the last link of a serial chain of hinge joints.

    Column j is (axis_j x (p - anchor_j), axis_j), all in the world frame: for hinges this
    is exact, and it costs a cross product per joint instead of a tree walk.
    """
    lin = xp.cross(joint_axis, site_pos[None, :] - joint_anchor)  # (nj, 3)
    return xp.concatenate([lin, joint_axis], axis=1).T  # (6, nj)


def orientation_error(rot: Any, rot_target: Any, xp: Any = jnp) -> Any:
    """World-frame rotation vector (small-angle) taking `rot` towards `rot_target`."""
    return 0.5 * xp.sum(xp.cross(rot.T, rot_target.T), axis=0)


def dls_step(
    jac: Any,
    error: Any,
    q: Any,
    q_rest: Any,
    damping: float,
    nullspace_gain: float,
    xp: Any = jnp,
) -> Any:
    """Joint displacement reducing the 6-D `error`, with a null-space pull to `q_rest`.

    dq = J^T (J J^T + lambda^2 I)^-1 e  +  (I - J^+ J) k (q_rest - q)
    """
    jjt = jac @ jac.T + (damping**2) * xp.eye(jac.shape[0])
    j_pinv = jac.T @ xp.linalg.solve(jjt, xp.eye(jac.shape[0]))
    task = j_pinv @ error
    null = (xp.eye(jac.shape[1]) - j_pinv @ jac) @ (nullspace_gain * (q_rest - q))
    return task + null


def yaw_rotation(yaw: Any, xp: Any = jnp) -> Any:
    """Rotation matrix about the world z axis."""
    c, s = xp.cos(yaw), xp.sin(yaw)
    zero, one = xp.zeros_like(c), xp.ones_like(c)
    return xp.stack([xp.stack([c, -s, zero]), xp.stack([s, c, zero]), xp.stack([zero, zero, one])])
