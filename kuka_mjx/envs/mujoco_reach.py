"""The reach task on plain C MuJoCo (float64, CPU): one robot, for rollouts, videos and Gymnasium.

`MujocoReach` is the twin of `kuka_mjx.envs.reach.ReachEnv`: same MJCF, same home pose, and
the task math — displacement, target, DLS IK step, rate limit, distance, reward and
observation — is the MJX task's own xp-generic functions (reach.py, arm.py,
reach_observation.py) called with `xp=np`, so the two cannot drift apart. The fingertip
Jacobian comes from `ik.site_jacobian` on `data.xanchor`/`data.xaxis` (inside
`arm.ik_joint_step`): for the arm's chain of hinges it equals `mujoco.mj_jacSite`
(tests/envs/test_parity.py checks this), and calling it keeps a single IK implementation.

A robot's perturbation is the one `perturbations.scenario(name, robots).stacked(OBS_SIZE)` gives
robot `robot`, converted to numpy, applied by the same `Perturbation` methods and task
functions as in MJX; its variable noise (IV/OV/EV/GV) is drawn from the env's numpy Generator
(MJX draws it from jax keys, so noisy episodes are statistically, not bitwise, the same).
Noise is drawn every step even for a clean robot, so a clean and a perturbed env seeded alike
see the same block poses. Calibration errors are modelled the other way round on purpose:
this env simulates the *true* arm (its base really moved by a BF offset, its joints at their
true angles), so renders show the arm where it is, and the robot's belief is derived
(`believed_pose` at the readings, less the base offset); MJX simulates the belief and derives
the truth. The parity test checks that the two agree.

Parity with MJX (tests/envs/test_parity.py), for both arms. The kinematic arm (the default)
applies the same `position_control` law and then `mj_kinematics`. The dynamic arm's step is
C MuJoCo's `mj_step2` then `mj_step1`, the order ReachEnv._physics_step uses, so `data`
kinematics always match `qpos`; both use the MJCF's Euler integrator with implicit joint
damping. Over 200 steps of pseudo-random actions from one start state, fingertips agree
to ~4e-6 m on the original-speed arms and ~1e-6 m on the rated-speed ones (the test allows
1e-5 m): what remains is MJX's float32 against float64 here, accumulated in the joint
angles. One modelled difference of the dynamic arm: C MuJoCo's step also runs the
constraint stage, so a joint pushed past its range would feel a limit force that MJX's
`qacc_smooth` step leaves out; joint targets are clipped to the joint ranges, and the
parity test's trajectories never reach one.
"""

from __future__ import annotations

from typing import Any

import jax
import mujoco
import numpy as np

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.arm import believed_pose, ik_joint_step, position_control, rate_limit
from kuka_mjx.envs.reach import (
    SceneIds,
    advance_target,
    block_distance,
    delay_line,
    displacement,
    home_qpos,
    load_model,
    reward_fn,
    yaw_quat,
)
from kuka_mjx.envs.reach_config import CALIBRATION_SIZE, LAST_REACH_SIZE, OBS_SIZE, ReachConfig
from kuka_mjx.envs.reach_observation import calibration_reading, observation_of, observe


def robot_perturbation(
    scenario: str = "base",
    robot: int = 0,
    robots: int = pert.DEFAULT_ROBOTS,
    magnitude: float | None = None,
    magnitudes: str = pert.DEFAULT_MAGNITUDES,
    offsets: str = pert.DEFAULT_OFFSETS,
) -> tuple[pert.Perturbation, str, float]:
    """Robot `robot`'s perturbation in `scenario` (numpy leaves), its kind and (first kind's) magnitude.

    ValueError for an unknown scenario or a robot index outside the scenario.
    """
    p, sc = _robot(scenario, robot, robots, magnitude, magnitudes, offsets)
    return p, sc.kinds[robot], sc.magnitudes[robot]


def _robot(
    scenario: str, robot: int, robots: int, magnitude: float | None, magnitudes: str, offsets: str
) -> tuple[pert.Perturbation, pert.Scenario]:
    sc = pert.scenario(scenario, robots, magnitude, magnitudes, offsets)
    if not 0 <= robot < sc.num_robots:
        raise ValueError(f"robot {robot} is out of range: scenario {scenario} has robots 0..{sc.num_robots - 1}")
    # Delays stay whole numbers (ring-buffer indices); everything else float64 as the simulator.
    p = jax.tree.map(
        lambda x: np.asarray(x[robot], np.int64 if x.dtype == np.int32 else np.float64), sc.stacked(OBS_SIZE)
    )
    return p, sc


class MujocoReach:
    """One robot reaching for a block, on C MuJoCo. `reset(seed)` -> obs, `step(action)` -> obs, reward, done, info."""

    def __init__(
        self,
        config: ReachConfig | None = None,
        scenario: str = "base",
        robot: int = 0,
        magnitude: float | None = None,
        robots: int = pert.DEFAULT_ROBOTS,
        seed: int | None = None,
        magnitudes: str = pert.DEFAULT_MAGNITUDES,
        offsets: str = pert.DEFAULT_OFFSETS,
    ):
        self.config = config or ReachConfig()
        self.model = load_model()
        self.scenario, self.robot = scenario, robot
        self.perturbation, sc = _robot(scenario, robot, robots, magnitude, magnitudes, offsets)
        self.kind, self.magnitude, self.label = sc.kinds[robot], sc.magnitudes[robot], sc.label(robot)
        # BF: this arm's base truly sits base_offset away from where its kinematics (and MJX) put it.
        self.model.body_pos[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "base")] += (
            self.perturbation.base_offset
        )
        self.data = mujoco.MjData(self.model)
        self.ids = SceneIds.of(self.model)
        self.home_qpos = home_qpos(self.config)
        self.rng = np.random.default_rng(seed)
        self.target = np.asarray(self.config.home_fingertip, np.float64)
        self.target_yaw = 0.0
        self.block_pos = np.zeros(3)
        self.block_yaw = 0.0
        self.steps = 0
        self.encoder_error = np.zeros(pert.JOINTS)  # readings minus true joint angles (EF/EV)
        self.ctrl_read = self.home_qpos.copy()  # the servo setpoints, in readings (dynamic arm)
        self.obs_history = np.zeros((pert.MAX_DELAY + 1, OBS_SIZE))
        self.action_history = np.zeros((pert.MAX_DELAY + 1, self.config.action_size))
        self.last_sensed = np.zeros(OBS_SIZE)  # the "history" observation's previous sensed values
        self.calibration = np.zeros(CALIBRATION_SIZE)  # the "calibration" observation's reading of this episode
        # The "last-reach" observation's reading, kept across resets: zero until the first reach ends.
        self.last_reach = np.zeros(LAST_REACH_SIZE)
        self.reset()

    @property
    def observation_size(self) -> int:
        return self.config.observation_size

    @property
    def action_size(self) -> int:
        return self.config.action_size

    @property
    def fingertip(self) -> np.ndarray:
        """Where the fingertip truly is (this env simulates the true arm)."""
        return self.data.site_xpos[self.ids.fingertip].copy()

    @property
    def distance(self) -> float:
        """Fingertip to block surface, metres."""
        d = block_distance(self.config, self.data.site_xpos[self.ids.fingertip], self.block_pos, self.block_yaw, np)
        return float(d)

    def reset(
        self,
        seed: int | np.random.Generator | None = None,
        block_pos: Any = None,
        block_yaw: float | None = None,
    ) -> np.ndarray:
        """A fresh episode: arm at home, block at a newly drawn pose (or the one given).

        `seed` reseeds the env's Generator (an int) or replaces it (a Generator, as
        Gymnasium's `np_random`); None continues the current stream.
        """
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        elif seed is not None:
            self.rng = np.random.default_rng(seed)
        cfg = self.config
        # Drawn even when a pose is given, so the stream does not depend on it.
        lo = (cfg.block_x[0], cfg.block_y[0], cfg.block_yaw[0])
        hi = (cfg.block_x[1], cfg.block_y[1], cfg.block_yaw[1])
        x, y, yaw = self.rng.uniform(lo, hi)
        pos = np.array([x, y, cfg.block_z]) if block_pos is None else np.asarray(block_pos, np.float64)
        self.block_pos = pos
        self.block_yaw = float(yaw if block_yaw is None else block_yaw)

        # The arm is homed by its encoders: the readings at home, the true joints at home less the error.
        self.encoder_error = self.perturbation.reset_encoder_error()
        self.ctrl_read = self.home_qpos.copy()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.home_qpos - self.encoder_error
        d.ctrl[:] = self.ctrl_read - self.encoder_error
        d.mocap_pos[0] = self.block_pos  # only for renders: contacts are off
        d.mocap_quat[0] = yaw_quat(self.block_yaw, np)
        mujoco.mj_forward(m, d)
        self.target = np.asarray(cfg.home_fingertip, np.float64)
        self.target_yaw = 0.0
        self.steps = 0
        obs = self._observe()
        if cfg.observation == "calibration":  # drawn only then, so the other observations' streams stay as they were
            self.calibration = self._measured_offset()
        self.obs_history = np.broadcast_to(obs, self.obs_history.shape).copy()
        self.action_history = np.zeros_like(self.action_history)
        return self._augment(obs, np.zeros(self.action_size))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """One control step: command -> IK -> physics -> observation, reward, done."""
        cfg, m, d, p = self.config, self.model, self.data, self.perturbation
        sent = np.asarray(action, np.float64)
        action, self.action_history = delay_line(self.action_history, sent, p.act_delay, self.steps, np)
        dxyz, dyaw = displacement(cfg, action, np)
        dxyz = p.corrupt_displacement(dxyz, self.rng)
        self.target, target_yaw = advance_target(cfg, self.target, self.target_yaw, dxyz, dyaw, np)
        self.target_yaw = float(target_yaw)
        # Once per control step, as MJX: the readings after it carry `error_next`.
        error_next, gain = p.joint_errors(self.rng)
        n = self.ids.nq_arm
        for i in range(cfg.action_repeat):
            q = d.qpos[:n].copy()  # the true angles
            read = q + self.encoder_error
            s = self._believed()
            dq_ik = ik_joint_step(cfg, s, self.target, self.target_yaw, read, self.home_qpos, np) * gain
            if cfg.arm == "kinematic":  # as ReachEnv._arm_step: the joints follow the law, then kinematics
                q_new = position_control(cfg, m, q, dq_ik, np)
                d.qvel[:n] = (q_new - q) / m.opt.timestep
                d.qpos[:n] = q_new
                d.ctrl[:] = q + dq_ik
                mujoco.mj_kinematics(m, d)
            else:
                # The servos regulate the readings: their true setpoint is the reading's less the error.
                self.ctrl_read = rate_limit(cfg, m, self.ctrl_read, read + dq_ik, np)
                d.ctrl[:] = self.ctrl_read - self.encoder_error
                # Second half of the step first, then the position/velocity stages, as
                # ReachEnv._physics_step: kinematics stay current with qpos.
                mujoco.mj_step2(m, d)
                mujoco.mj_step1(m, d)
            if i == cfg.action_repeat - 1:
                self.encoder_error = error_next
        self.steps += 1
        distance = self.distance
        reward, success = reward_fn(cfg, np.float64(distance), np)
        success = bool(success)
        truncated = not success and self.steps >= cfg.max_episode_steps
        info = {"distance": distance, "success": success, "truncated": truncated, "steps": self.steps}
        obs, self.obs_history = delay_line(self.obs_history, self._observe(), p.obs_delay, self.steps, np)
        obs = self._augment(obs, sent)
        if cfg.observation == "last-reach" and (success or truncated):  # the next episode observes this reach's end
            self.last_reach = self._measured_offset()
        return obs, float(reward), success or truncated, info

    def _augment(self, sensed: np.ndarray, sent: np.ndarray) -> np.ndarray:
        """The observation of the task's kind (reach_observation.observation_of), from the `sensed` values."""
        last = self.last_sensed if self.steps else sensed  # at a reset: nothing moved yet
        self.last_sensed = sensed
        reading = self.last_reach if self.config.observation == "last-reach" else self.calibration
        return observation_of(self.config, sensed, sent, last, self.perturbation, np, reading)

    def _measured_offset(self) -> np.ndarray:
        """calibration_reading of the fingertip now (the noise drawn from the env's stream), as
        ReachEnv._measured_offset: the "calibration" check at a reset, the "last-reach" one at a reach's end."""
        noise = self.config.calibration_noise * self.rng.standard_normal(CALIBRATION_SIZE)
        return calibration_reading(self.fingertip, self._believed()["fingertip_pos"], noise)

    def _believed(self) -> dict[str, np.ndarray]:
        """The poses the robot believes in: its kinematics at its readings (true angles + encoder error)."""
        return believed_pose(self._believed_base(), self.encoder_error, np)

    def _believed_base(self) -> dict[str, np.ndarray]:
        """The poses as the robot's kinematics place them: this model's true ones less the base offset."""
        s = self.ids.read(self.data)
        shift = self.perturbation.base_offset
        return {
            **s,
            "gripper_pos": s["gripper_pos"] - shift,
            "fingertip_pos": s["fingertip_pos"] - shift,
            "joint_anchor": s["joint_anchor"] - shift,
        }

    def _observe(self) -> np.ndarray:
        """What the robot observes, undelayed: the poses of its readings (true angles + encoder error)."""
        sensed = observe(self._believed(), self.block_pos, self.block_yaw, np)
        return self.perturbation.corrupt_observation(sensed, self.rng)
