"""The reach task's settings: `ReachConfig`, the choices its fields take, and the check of its fields.

`ReachConfig` is everything that defines the task (defaults reproduce the original environment);
`check_fields` checks a config's fields read from a file (a policy.json) before one is built. The
choice lists (`ACTION_MODES`, `ARM_MODELS`, `OBSERVATIONS`), the named joint-speed caps
(`JOINT_SPEEDS`) and the observation sizes are here because the config's fields, defaults and
`observation_size` are made of them. The task itself is kuka_mjx.envs.reach.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np

from kuka_mjx import validate

ActionMode = Literal["full", "xy-descend"]
ACTION_MODES: tuple[str, ...] = ("full", "xy-descend")
ArmModel = Literal["kinematic", "dynamic"]
ARM_MODELS: tuple[str, ...] = ("kinematic", "dynamic")
Observation = Literal["paper", "history", "oracle", "group", "calibration", "last-reach"]
OBSERVATIONS: tuple[str, ...] = ("paper", "history", "oracle", "group", "calibration", "last-reach")
# Rated joint speeds of the LBR iiwa 14 R820 (data sheet: 85, 85, 100, 75, 130, 135, 135 deg/s).
IIWA14_MAX_JOINT_SPEED = (1.483, 1.483, 1.745, 1.309, 2.269, 2.356, 2.356)
# The original's motors (PyBullet POSITION_CONTROL in kuka.py): maxVelocity 0.35 rad/s on every
# joint, positionGain 0.3 (measured: each 240 Hz step closes 30 % of a joint's error).
ORIGINAL_MAX_JOINT_SPEED = (0.35,) * 7
ORIGINAL_POSITION_GAIN = 0.3
JOINT_SPEEDS = {"original": ORIGINAL_MAX_JOINT_SPEED, "rated": IIWA14_MAX_JOINT_SPEED}
OBS_SIZE = 9  # the length of observe()'s vector: what the robot senses, and what sensing errors corrupt
HISTORY_SIZE = 3  # the observed gripper displacement the "history" observation adds (with the last action)
ORACLE_SIZE = 3 + OBS_SIZE  # the true mean command and sensing errors the "oracle" observation adds
GROUP_SIZE = 1  # the "group" observation's flag: 1 on a perturbed robot, 0 on a clean one
CALIBRATION_SIZE = 3  # the "calibration" observation's reading: measured less believed fingertip, metres
LAST_REACH_SIZE = CALIBRATION_SIZE  # the "last-reach" observation's reading: the same difference, at a reach's end
# The observations that carry something from one episode into the next, and the `state.info` fields
# that carry it (ReachEnv.memory_fields).
MEMORY_FIELDS: dict[str, tuple[str, ...]] = {"last-reach": ("last_reach",)}


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    """Everything that defines the task. Defaults reproduce the original environment."""

    action_mode: ActionMode = "full"  # "full": [dx, dy, dz, dyaw]; "xy-descend": [dx, dy], z falls
    # "paper": the original's 9 sensed values. "history": those, the action the policy sent last and
    # the sensed gripper displacement since the step before (issue 12): with them a robot can infer
    # an error in what it does (OF/OV) online, without privileged information. "oracle": the 9 and
    # the robot's true mean command and sensing errors, which no deployed robot knows: an upper bound.
    # "group": the 9 and one flag, 1 if the robot carries an error of any kind (0 if clean): it
    # tells a policy which group it acts for, not what the error is (privileged too).
    # "calibration": the 9 and a calibration check made once per episode at the start pose: where
    # an external measurement (noise `calibration_noise`) places the fingertip, less where the
    # robot's kinematics place it. It reads an encoder or base error (EF/EV/BF), and nothing of
    # a command or sensing error; a fleet can make the check, so it is not privileged.
    # "last-reach": the 9 and the same difference measured where the robot's previous reach ended
    # (a camera watching the reaches, no check of its own): one episode late, at the pose the reach
    # ended in, and zero until a robot's first episode ends. It is the one observation that lives
    # across episodes (ReachEnv.memory_fields), so an evaluation plays one unscored episode first.
    observation: Observation = "paper"
    calibration_noise: float = 0.002  # metres, sd per axis of the external measurement (a camera's)
    max_episode_steps: int = 1200
    action_repeat: int = 1  # physics steps (240 Hz) per control step
    max_step: float = 0.005  # metres per step at |action| = 1 (the original's dv)
    max_yaw_step: float = 0.05  # radians per step at |action| = 1 (the original's da)
    descend_step: float = 0.002  # metres per step of the xy-descend mode
    workspace_x: tuple[float, float] = (0.50, 0.65)
    workspace_y: tuple[float, float] = (-0.17, 0.22)
    workspace_z: tuple[float, float] = (-0.175, 0.45)  # floor: 5 mm above the tray floor
    max_target_yaw: float = 2.9
    home_fingertip: tuple[float, float, float] = (0.537, 0.0, 0.25)
    # "kinematic": every joint follows PyBullet's position-control law (position_control) and
    # only the kinematics are recomputed: the original's 200 N m motors made its arm
    # effectively kinematic. "dynamic": MuJoCo position servos tracking rate-limited targets.
    arm: ArmModel = "kinematic"
    # rad/s cap of every joint: the original's 0.35 on all seven (JOINT_SPEEDS["rated"] is the
    # LBR iiwa 14 data sheet's). The kinematic arm caps each joint on its own, as PyBullet
    # does; the dynamic arm scales the whole joint step down together (rate_limit).
    max_joint_speed: tuple[float, ...] = ORIGINAL_MAX_JOINT_SPEED
    position_gain: float = ORIGINAL_POSITION_GAIN  # kinematic arm: share of joint error closed per step
    ik_damping: float = 0.05
    ik_nullspace_gain: float = 0.05
    block_x: tuple[float, float] = (0.55, 0.67)
    block_y: tuple[float, float] = (0.0, 0.2)
    block_yaw: tuple[float, float] = (np.pi / 2, 3 * np.pi / 2)
    block_z: float = -0.15  # resting on the tray floor, as the original
    block_half_extents: tuple[float, float, float] = (0.03, 0.015, 0.03)
    success_distance: float = 0.008
    far_distance: float = 1.0
    far_reward: float = -1000.0
    distance_weight: float = 10.0
    step_cost: float = 1.0
    success_bonus: float = 1000.0

    @property
    def action_size(self) -> int:
        return 4 if self.action_mode == "full" else 2

    @property
    def observation_size(self) -> int:
        extra = {
            "paper": 0,
            "history": self.action_size + HISTORY_SIZE,
            "oracle": ORACLE_SIZE,
            "group": GROUP_SIZE,
            "calibration": CALIBRATION_SIZE,
            "last-reach": LAST_REACH_SIZE,
        }
        return OBS_SIZE + extra[self.observation]


def check_fields(fields: dict[str, Any]) -> None:
    """Fields of a ReachConfig (by name, e.g. read from a policy.json) of their declared types, and
    its loop counts bounded: a damaged file must not make a rollout run for ever."""
    validate.check_types(fields, validate.declared_types(ReachConfig))
    validate.whole("max_episode_steps", fields.get("max_episode_steps", 1), 1, validate.MAX_EPISODE_STEPS)
    validate.whole("action_repeat", fields.get("action_repeat", 1), 1, validate.MAX_ACTION_REPEAT)
    validate.real("calibration_noise", fields.get("calibration_noise", 0.0), 0.0, 1.0)  # metres: a 1 m sd is no check
