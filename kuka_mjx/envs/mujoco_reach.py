"""The reach task on plain C MuJoCo (float64, CPU): one robot, for rollouts, videos and Gymnasium.

`MujocoReach` is the twin of `kuka_mjx.envs.reach.ReachEnv`: same MJCF, same home pose, and
the task math — displacement, target, DLS IK step, rate limit, distance, reward and
observation — is reach.py's own xp-generic functions called with `xp=np`, so the two
cannot drift apart. The fingertip Jacobian comes from `ik.site_jacobian` on
`data.xanchor`/`data.xaxis` (inside `reach.ik_joint_step`): for the arm's chain of hinges
it equals `mujoco.mj_jacSite` (tests/test_parity.py checks this), and calling it keeps
a single IK implementation.

A robot's perturbation is the one `perturbations.scenario(name, robots).stacked(OBS_SIZE)` gives
robot `robot`, converted to numpy, applied by the same `Perturbation` methods as in MJX;
its IV/OV noise is drawn from the env's numpy Generator (MJX draws it from jax keys, so
noisy episodes are statistically, not bitwise, the same). Noise is drawn every step even
for a clean robot, so a clean and a perturbed env seeded alike see the same block poses.

Parity with MJX (tests/test_parity.py), for both arms. The kinematic arm (the default)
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
from kuka_mjx.envs.reach import (
    OBS_SIZE,
    ReachConfig,
    SceneIds,
    advance_target,
    block_distance,
    displacement,
    home_qpos,
    ik_joint_step,
    load_model,
    observe,
    position_control,
    rate_limit,
    reward_fn,
    yaw_quat,
)


def robot_perturbation(
    scenario: str = "base", robot: int = 0, robots: int = pert.DEFAULT_ROBOTS, magnitude: float | None = None
) -> tuple[pert.Perturbation, str, float]:
    """Robot `robot`'s perturbation in `scenario` (numpy leaves), its kind and magnitude.

    ValueError for an unknown scenario or a robot index outside the scenario.
    """
    sc = pert.scenario(scenario, robots, magnitude)
    if not 0 <= robot < sc.num_robots:
        raise ValueError(f"robot {robot} is out of range: scenario {scenario} has robots 0..{sc.num_robots - 1}")
    p = jax.tree.map(lambda x: np.asarray(x[robot], np.float64), sc.stacked(OBS_SIZE))
    return p, sc.kinds[robot], sc.magnitudes[robot]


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
    ):
        self.config = config or ReachConfig()
        self.model = load_model()
        self.data = mujoco.MjData(self.model)
        self.ids = SceneIds.of(self.model)
        self.home_qpos = home_qpos(self.config)
        self.scenario, self.robot = scenario, robot
        self.perturbation, self.kind, self.magnitude = robot_perturbation(scenario, robot, robots, magnitude)
        self.rng = np.random.default_rng(seed)
        self.target = np.asarray(self.config.home_fingertip, np.float64)
        self.target_yaw = 0.0
        self.block_pos = np.zeros(3)
        self.block_yaw = 0.0
        self.steps = 0
        self.reset()

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return self.config.action_size

    @property
    def fingertip(self) -> np.ndarray:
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

        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.home_qpos
        d.ctrl[:] = self.home_qpos
        d.mocap_pos[0] = self.block_pos  # only for renders: contacts are off
        d.mocap_quat[0] = yaw_quat(self.block_yaw, np)
        mujoco.mj_forward(m, d)
        self.target = np.asarray(cfg.home_fingertip, np.float64)
        self.target_yaw = 0.0
        self.steps = 0
        return self._observe()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """One control step: command -> IK -> physics -> observation, reward, done."""
        cfg, m, d, p = self.config, self.model, self.data, self.perturbation
        dxyz, dyaw = displacement(cfg, np.asarray(action, np.float64), np)
        dxyz = p.corrupt_displacement(dxyz, self.rng)
        self.target, target_yaw = advance_target(cfg, self.target, self.target_yaw, dxyz, dyaw, np)
        self.target_yaw = float(target_yaw)
        n = self.ids.nq_arm
        for _ in range(cfg.action_repeat):
            q = d.qpos[:n].copy()
            dq_ik = ik_joint_step(cfg, self.ids.read(d), self.target, self.target_yaw, q, self.home_qpos, np)
            if cfg.arm == "kinematic":  # as ReachEnv._arm_step: the joints follow the law, then kinematics
                q_new = position_control(cfg, m, q, dq_ik, np)
                d.qvel[:n] = (q_new - q) / m.opt.timestep
                d.qpos[:n] = q_new
                d.ctrl[:] = q + dq_ik
                mujoco.mj_kinematics(m, d)
                continue
            d.ctrl[:] = rate_limit(cfg, m, d.ctrl, q + dq_ik, np)
            # Second half of the step first, then the position/velocity stages, as
            # ReachEnv._physics_step: kinematics stay current with qpos.
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
        self.steps += 1
        distance = self.distance
        reward, success = reward_fn(cfg, np.float64(distance), np)
        success = bool(success)
        truncated = not success and self.steps >= cfg.max_episode_steps
        info = {"distance": distance, "success": success, "truncated": truncated, "steps": self.steps}
        return self._observe(), float(reward), success or truncated, info

    def _observe(self) -> np.ndarray:
        obs = observe(self.ids.read(self.data), self.block_pos, self.block_yaw, np)
        return self.perturbation.corrupt_observation(obs, self.rng)
