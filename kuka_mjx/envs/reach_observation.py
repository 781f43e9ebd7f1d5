"""What the reach task's policy observes, written once over an array module `xp` (jnp in MJX, np in
the C-MuJoCo twin kuka_mjx.envs.mujoco_reach).

`observe` gives the OBS_SIZE values the robot senses (the original's getExtendedObservation: what
sensing errors corrupt); `observation_of` builds the observation of the config's kind from them:
those values alone ("paper"), with the last action and the sensed displacement ("history"), with
the robot's true errors ("oracle"), with a flag saying whether it carries an error ("group"), with
a calibration check of its kinematics made at the episode's start ("calibration"), or with the same
difference read where the robot's previous reach ended ("last-reach").
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.arm import GRIPPER_DOWN
from kuka_mjx.envs.reach_config import HISTORY_SIZE, ReachConfig


def observe(s: dict[str, Any], block_pos: Any, block_yaw: Any, xp: Any = jnp) -> Any:
    """The OBS_SIZE = 9 observations of the original's getExtendedObservation.

    [gripper x, y, z, yaw, pitch, roll, block x and y in the gripper frame, block yaw
    relative to the gripper]. Angles are measured from the gripper-down pose: the raw
    Euler angles of a downward gripper sit on the +-pi seam and would jump by 2 pi.
    """
    rot = s["gripper_rot"] @ GRIPPER_DOWN.T  # world rotation away from gripper-down
    roll = xp.arctan2(rot[2, 1], rot[2, 2])
    pitch = xp.arcsin(xp.clip(-rot[2, 0], -1.0, 1.0))
    yaw = xp.arctan2(rot[1, 0], rot[0, 0])
    rel = s["gripper_rot"].T @ (block_pos - s["gripper_pos"])
    rel_yaw = xp.arctan2(xp.sin(block_yaw - yaw), xp.cos(block_yaw - yaw))
    return xp.stack([*s["gripper_pos"], yaw, pitch, roll, rel[0], rel[1], rel_yaw])


def observation_of(
    config: ReachConfig,
    sensed: Any,
    sent: Any,
    last_sensed: Any,
    p: pert.Perturbation,
    xp: Any,
    reading: Any = None,
) -> Any:
    """What the policy observes, of `config.observation`'s kind, from the OBS_SIZE `sensed` values:
    them alone ("paper"), with the history (`sent`: the action the policy sent last; `last_sensed`:
    the sensed values of the step before), with the robot's true errors (`p`, "oracle"), with its
    group (`p.perturbed`, "group"), or with a `reading` of calibration_reading's: the episode's
    check ("calibration") or the one made as the previous reach ended ("last-reach")."""
    if config.observation == "history":
        return with_history(sensed, sent, last_sensed, xp)
    if config.observation == "oracle":
        return with_oracle(sensed, p, xp)
    if config.observation == "group":
        return xp.concatenate([sensed, xp.asarray(p.perturbed, sensed.dtype).reshape(1)])
    if config.observation in ("calibration", "last-reach"):
        return xp.concatenate([sensed, xp.asarray(reading, sensed.dtype)])
    return sensed


def calibration_reading(true_tip: Any, believed_tip: Any, noise: Any) -> Any:
    """The "calibration" and "last-reach" observations' reading: where an external measurement places
    the fingertip (its true position plus `noise`), less where the robot's kinematics place it.

    Zero, to the measurement's noise, on a robot whose kinematics are right, however wrong what it
    senses (IF) or does (OF) may be; the fingertip's offset at the start pose under EF/EV/BF. A
    robot's own observations cannot carry this (under EF/BF they equal a clean robot's), which is
    why it is measured from outside.
    """
    return true_tip - believed_tip + noise


def with_history(sensed: Any, sent: Any, last_sensed: Any, xp: Any) -> Any:
    """The "history" observation: the OBS_SIZE `sensed` values, the action the policy sent last
    (clipped, as the env applies it) and the sensed gripper displacement since the step before.

    All three are what the robot itself saw and did (sensing errors and delays included), so a
    policy can compare what it asked for with what it saw happen.
    """
    return xp.concatenate([sensed, xp.clip(sent, -1.0, 1.0), sensed[:HISTORY_SIZE] - last_sensed[:HISTORY_SIZE]])


def with_oracle(sensed: Any, p: pert.Perturbation, xp: Any) -> Any:
    """The "oracle" observation: the OBS_SIZE `sensed` values and the robot's true mean errors, on
    its commanded displacement (3, metres) and on its observations (OBS_SIZE): privileged
    information no deployed robot has, the upper bound for the methods that must infer it."""
    command = p.act_offset + 0.5 * (p.act_noise_low + p.act_noise_high)
    sensing = p.obs_offset + 0.5 * (p.obs_noise_low + p.obs_noise_high)
    return xp.concatenate([sensed, xp.asarray(command, sensed.dtype), xp.asarray(sensing, sensed.dtype)])
