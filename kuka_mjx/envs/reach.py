"""Kuka iiwa reach task: a pure-functional MJX environment.

The arm starts above a tray with its gripper pointing down; every episode a block is
dropped at a random pose in the tray; the policy moves the fingertip with Cartesian
displacement commands that differential IK turns into joint position targets. Reward,
observation and limits follow the PyBullet KukaGymEnv the study modified (see README,
"Differences from the original").

`reset(rng)` and `step(state, action)` are pure, jit- and vmap-able, and follow the
Brax `Env` interface; `reset(rng)` starts a clean robot. A robot's perturbation
(kuka_mjx.perturbations) enters through `reset_perturbed(rng, perturbation)` (what
kuka_mjx.envs.wrappers.RobotBatch calls) and lives in `state.info["perturbation"]`: it is
data carried with the state, not a code path.

`pipeline_state` is the arm as the robot's own software sees it: its joint angles are the
encoder readings (true angles + the encoder error, EF/EV) and its base is where the robot's
kinematic model puts it. IK, null space and observation read it as they always did; the
truth is derived: the true joints are the readings less `info["encoder_error"]`, and the true
fingertip (reward, success) is `believed_pose` at the true angles plus the base offset (BF);
`ReachEnv.fingertip(state)` gives it. One step, where each kind enters:
  action delay (DO) -> command error (OF/OV) -> target -> IK on the readings -> x gain (GF/GW/GV)
  -> the true joints move -> new readings (new EV draw) -> reward on the true fingertip ->
  observation of the readings' poses -> observation error (IF/IV) -> observation delay (DI).
At a reset the arm is homed by its readings: readings at the home pose, true joints at home
less the encoder error. With every error zero each stage is the identity bit for bit, and the
computations the paper's kinds go through are the ones they always were (XLA's fusion, and so
float rounding, depends on them: tests/project/test_regression.py pins the numbers).

The task math (observation, distance, reward, command handling) is written once, over an
array module `xp`, and shared with the plain-MuJoCo twin in kuka_mjx.mujoco_reach.
Beside this file: the config and its field checks (reach_config.py), the arm's IK step and motion
law (arm.py), the observations (reach_observation.py); the names other modules import from here
are re-exported.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from kuka_mjx import perturbations as pert
from kuka_mjx.envs import ik
from kuka_mjx.envs.arm import believed_pose, ik_joint_step, position_control, rate_limit, true_fingertip
from kuka_mjx.envs.reach_config import (
    ACTION_MODES,
    ARM_MODELS,
    CALIBRATION_SIZE,
    JOINT_SPEEDS,
    LAST_REACH_SIZE,
    MEMORY_FIELDS,
    OBS_SIZE,
    OBSERVATIONS,
    ORIGINAL_MAX_JOINT_SPEED,
    ReachConfig,
    check_fields,
)
from kuka_mjx.envs.reach_observation import calibration_reading, observation_of, observe

__all__ = [  # the task's API, and what it re-exports of reach_config.py and arm.py for its importers
    "ACTION_MODES", "ARM_MODELS", "ASSET", "JOINT_SPEEDS", "MJCF", "OBS_SIZE", "OBSERVATIONS",
    "ORIGINAL_MAX_JOINT_SPEED", "PAPER_JOINTS", "ReachConfig", "ReachEnv", "SceneIds", "advance_target",
    "asset_path", "believed_pose", "block_distance", "check_fields", "default_config", "delay_line",
    "displacement", "home_qpos", "ik_joint_step", "load_model", "position_control", "rate_limit", "reward_fn",
    "sample_block", "yaw_quat",
]  # fmt: skip

# The original's initial joint pose (PyBullet kuka.py), gripper down.
PAPER_JOINTS = (0.006, 0.413, -0.011, -1.589, 0.005, 1.138, -0.007)


def default_config() -> ReachConfig:
    return ReachConfig()


class ReachEnv(Env):
    """One robot reaching for a block. Wrap it (kuka_mjx.envs.wrappers) for many robots."""

    def __init__(self, config: ReachConfig | None = None):
        self.config = config or default_config()
        if self.config.action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action mode {self.config.action_mode!r}; expected one of {ACTION_MODES}")
        if self.config.arm not in ARM_MODELS:
            raise ValueError(f"unknown arm {self.config.arm!r}; expected one of {ARM_MODELS}")
        if self.config.observation not in OBSERVATIONS:
            raise ValueError(f"unknown observation {self.config.observation!r}; expected one of {OBSERVATIONS}")
        self.mj_model = load_model()
        self.mjx_model = mjx.put_model(self.mj_model)
        self.ids = SceneIds.of(self.mj_model)
        self.home_qpos = home_qpos(self.config)
        home = mujoco.MjData(self.mj_model)
        home.qpos[:] = self.home_qpos
        home.ctrl[:] = self.home_qpos
        mujoco.mj_forward(self.mj_model, home)
        self._home_data = mjx.put_data(self.mj_model, home)

    # -- Brax Env interface -------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return self.config.observation_size

    @property
    def sensor_size(self) -> int:
        """The sensed observations (the first OBS_SIZE of every observation): what IF/IV corrupt."""
        return OBS_SIZE

    @property
    def action_size(self) -> int:
        return self.config.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def episode_fields(self) -> tuple[str, ...]:
        """The `state.info` entries a new episode starts afresh (wrappers.AutoReset takes them from
        a fresh reset); the rest, the perturbation and the rng, carry on across episodes."""
        fields = ("target", "target_yaw", "block_pos", "block_yaw", "steps")
        fields += ("encoder_error", "obs_history", "action_history")  # the error kinds' readings and latency
        kept = {"history": ("last_sensed",), "calibration": ("calibration",)}  # an observation's own memory
        return fields + kept.get(self.config.observation, ())

    @property
    def memory_fields(self) -> tuple[str, ...]:
        """The `state.info` entries an observation carries from one episode into the next (the
        last reach's reading): a fresh reset zeroes them, so an evaluation that starts robots
        afresh plays one episode before it scores (kuka_mjx.envs.episodes)."""
        return MEMORY_FIELDS.get(self.config.observation, ())

    def with_memory(self, obs: jax.Array, info: dict[str, Any]) -> jax.Array:
        """`obs` of a fresh reset (one robot's or a batch's) observing what `info`'s memory fields
        hold instead of the zeros a reset starts them at; `obs` itself when there are none."""
        if not self.memory_fields:
            return obs
        return obs.at[..., OBS_SIZE:].set(info["last_reach"].astype(obs.dtype))

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode of a clean robot: arm at home, block at a newly drawn pose."""
        return self.reset_perturbed(rng, pert.clean(OBS_SIZE))

    def reset_perturbed(
        self,
        rng: jax.Array,
        perturbation: pert.Perturbation,
        block_pos: jax.Array | None = None,
        block_yaw: jax.Array | None = None,
        in_use: dict[str, jax.Array] | None = None,
    ) -> State:
        """A fresh episode of a robot carrying `perturbation` (it stays in the state).

        The block pose is drawn from `rng` unless given (`block_pos`, `block_yaw`: the draw is
        made either way, so the rng stream does not depend on it). `in_use`: the batch's
        `perturbations.in_use` flags (RobotBatch passes them); by default this robot's own.
        """
        in_use = pert.in_use(perturbation) if in_use is None else in_use
        rng, k_block, k_obs = jax.random.split(rng, 3)
        drawn_pos, drawn_yaw = sample_block(self.config, k_block)
        block_pos = drawn_pos if block_pos is None else jnp.asarray(block_pos, jnp.float32)
        block_yaw = drawn_yaw if block_yaw is None else jnp.asarray(block_yaw, jnp.float32)
        data = self._home_data.replace(mocap_pos=block_pos[None], mocap_quat=yaw_quat(block_yaw)[None])
        obs = perturbation.corrupt_observation(observe(self.ids.read(data), block_pos, block_yaw), k_obs)
        info = {
            "rng": rng,
            "perturbation": perturbation,
            "target": jnp.asarray(self.config.home_fingertip, dtype=jnp.float32),
            "target_yaw": jnp.zeros(()),
            "block_pos": block_pos,
            "block_yaw": block_yaw,
            "steps": jnp.zeros((), jnp.int32),
            "truncation": jnp.zeros(()),
            # Encoders (EF/EV): readings minus true joint angles, for the readings in `data`.
            "encoder_error": perturbation.reset_encoder_error(),
            # Latency (DI/DO): what was observed and commanded in the last MAX_DELAY + 1 steps.
            "obs_history": jnp.broadcast_to(obs, (pert.MAX_DELAY + 1, *obs.shape)),
            "action_history": jnp.zeros((pert.MAX_DELAY + 1, self.action_size)),
        }
        if self.config.observation == "history":
            info["last_sensed"] = obs
        if self.config.observation == "calibration":  # fold_in: the other keys, and so their draws, stay as they were
            info["calibration"] = self._measured_offset(data, info, in_use, jax.random.fold_in(k_obs, 1))
        if self.memory_fields:  # no reach has ended yet (AutoReset and run_episodes carry the last one in)
            info["last_reach"] = jnp.zeros(LAST_REACH_SIZE)
        # Nothing sent yet, nothing moved: the history's action and displacement start at zero.
        obs = observation_of(self.config, obs, jnp.zeros(self.action_size), obs, perturbation, jnp, _reading(info))
        metrics = {"distance": self._distance(data, info, in_use), "success": jnp.zeros(())}
        return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

    def step(self, state: State, action: jax.Array, in_use: dict[str, jax.Array] | None = None) -> State:
        """One control step: command -> IK -> physics -> observation, reward, done.

        `in_use`: the batch's `perturbations.in_use` flags (RobotBatch passes them); by default
        this robot's own.
        """
        cfg, info = self.config, state.info
        p = info["perturbation"]
        in_use = pert.in_use(p) if in_use is None else in_use
        rng, k_act, k_obs = jax.random.split(info["rng"], 3)
        sent = action  # what the policy sent (a history observation records it, not its delayed copy)
        action, action_history = _maybe(
            in_use["delay"],
            lambda: delay_line(info["action_history"], action, p.act_delay, info["steps"], jnp),
            (action, info["action_history"]),
        )
        dxyz, dyaw = displacement(cfg, action, jnp)
        dxyz = p.corrupt_displacement(dxyz, k_act)
        target, target_yaw = advance_target(cfg, info["target"], info["target_yaw"], dxyz, dyaw, jnp)
        # Drawn once per control step (fold_in leaves the paper's keys, and so its numbers, as they were):
        # the readings after this step carry `delta`, the joints move `gain` x what they are told.
        no_noise = (p.enc_offset, 1.0 + p.gain_offset)
        delta_next, gain = _maybe(in_use["joint_noise"], lambda: p.joint_errors(jax.random.fold_in(k_act, 1)), no_noise)
        delta = info["encoder_error"]

        data = state.pipeline_state
        for i in range(cfg.action_repeat):
            error_after = delta_next if i == cfg.action_repeat - 1 else delta
            data = self._arm_step(data, target, target_yaw, delta, error_after, gain)
            delta = error_after

        info = {**info, "rng": rng, "target": target, "target_yaw": target_yaw, "action_history": action_history}
        info["encoder_error"] = delta_next
        distance = self._distance(data, info, in_use)
        reward, success = reward_fn(cfg, distance, jnp)
        steps = info["steps"] + 1
        truncation = jnp.where(success, 0.0, (steps >= cfg.max_episode_steps).astype(jnp.float32))
        done = jnp.maximum(success, truncation)
        info = {**info, "steps": steps, "truncation": truncation}
        obs = observe(self.ids.read(data), info["block_pos"], info["block_yaw"])
        obs = p.corrupt_observation(obs, k_obs)
        history = info["obs_history"]
        obs, info["obs_history"] = _maybe(
            in_use["delay"], lambda: delay_line(history, obs, p.obs_delay, steps, jnp), (obs, history)
        )
        sensed = obs
        obs = observation_of(cfg, sensed, sent, info.get("last_sensed"), p, jnp, _reading(info))
        if cfg.observation == "history":
            info["last_sensed"] = sensed
        if self.memory_fields:  # a reach that ends is measured; the episode's own observation keeps the last one
            reading = self._measured_offset(data, info, in_use, jax.random.fold_in(k_obs, 2))
            info["last_reach"] = jnp.where(done > 0, reading, info["last_reach"])
        metrics = {"distance": distance, "success": success}
        return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info)

    @functools.partial(jax.jit, static_argnums=0)  # called eagerly, its lax.cond would retrace every call
    def fingertip(self, state: State) -> jax.Array:
        """Where the fingertip truly is (the reward's), from the believed arm in `state.pipeline_state`."""
        return self._true_fingertip(state.pipeline_state, state.info, pert.in_use(state.info["perturbation"]))

    # -- the arm's motion law: command target -> IK -> joints ---------------------------

    def _arm_step(
        self,
        data: mjx.Data,
        target: jax.Array,
        target_yaw: jax.Array,
        error: jax.Array,
        error_after: jax.Array,
        gain: jax.Array,
    ) -> mjx.Data:
        """One 240 Hz step of the arm towards the IK solution for `target`.

        `data` holds the encoder readings: the true angles + `error`. IK works on them; the true
        joints move by `gain` x its step; the new readings carry `error_after`.
        """
        q = data.qpos[: self.ids.nq_arm]
        dq_ik = ik_joint_step(self.config, self.ids.read(data), target, target_yaw, q, self.home_qpos, jnp) * gain
        if self.config.arm == "kinematic":
            q_true = q - error
            q_new = position_control(self.config, self.mj_model, q_true, dq_ik, jnp)  # joint limits: true angles
            qvel = (q_new - q_true) / self.mj_model.opt.timestep
            # ctrl keeps the IK target, as the position servo's setpoint would. Kinematics are
            # all that IK, observation and reward read: no mass matrix, no integration.
            return mjx.kinematics(self.mjx_model, data.replace(qpos=q_new + error_after, qvel=qvel, ctrl=q + dq_ik))
        # The servos regulate what the encoders read, as a real arm's do; the dynamics are evaluated
        # at the readings, an O(encoder error) approximation of the mass matrix.
        ctrl = rate_limit(self.config, self.mj_model, data.ctrl, q + dq_ik, jnp)
        return self._physics_step(data.replace(ctrl=ctrl), error_after - error)

    def _physics_step(self, data: mjx.Data, reading_change: jax.Array) -> mjx.Data:
        # mjx.step would run the position stage (kinematics) before integrating, leaving
        # site poses one step stale. Running the second half of the step first and the
        # position/velocity stages after keeps `data` consistent with its qpos, so IK,
        # observation and reward all read the current pose with one kinematics pass per
        # step (C MuJoCo's mj_step2 then mj_step1). There are no constraints: contacts are
        # off and joint targets are clipped to the joint limits, so qacc is qacc_smooth.
        m = self.mjx_model
        data = mjx.fwd_actuation(m, data)
        data = mjx.fwd_acceleration(m, data)
        data = mjx.euler(m, data.replace(qacc=data.qacc_smooth))
        data = data.replace(qpos=data.qpos.at[: self.ids.nq_arm].add(reading_change))  # EV: a new reading
        data = mjx.fwd_position(m, data)
        return mjx.fwd_velocity(m, data)

    # -- task helpers -----------------------------------------------------------------

    def _true_fingertip(self, data: mjx.Data, info: dict[str, Any], in_use: dict[str, jax.Array]) -> jax.Array:
        s, error = self.ids.read(data), info["encoder_error"]
        tip = _maybe(in_use["encoder"], lambda: true_fingertip(s, error, jnp), s["fingertip_pos"])
        return tip + info["perturbation"].base_offset

    def _measured_offset(
        self, data: mjx.Data, info: dict[str, Any], in_use: dict[str, jax.Array], key: jax.Array
    ) -> jax.Array:
        """calibration_reading of the fingertip now, its measurement noise drawn from `key`: what the
        "calibration" check reads at a reset and the "last-reach" one as a reach ends."""
        noise = self.config.calibration_noise * jax.random.normal(key, (CALIBRATION_SIZE,))
        tip = self._true_fingertip(data, info, in_use)
        return calibration_reading(tip, self.ids.read(data)["fingertip_pos"], noise)

    def _distance(self, data: mjx.Data, info: dict[str, Any], in_use: dict[str, jax.Array]) -> jax.Array:
        tip = self._true_fingertip(data, info, in_use)
        return block_distance(self.config, tip, info["block_pos"], info["block_yaw"], jnp)


def _reading(info: dict[str, Any]) -> Any:
    """The external reading the observation carries, if any: this episode's check or the last reach's."""
    return info.get("calibration", info.get("last_reach"))


def _maybe(flag: jax.Array, compute: Any, otherwise: Any) -> Any:
    """compute() where `flag` holds, else `otherwise` (what compute gives when nothing is in use).

    Under RobotBatch `flag` is one value for the whole batch, so lax.cond runs one branch; with a
    per-robot flag (vmapped by hand) it becomes a select and both run: the same result, slower.
    """
    return jax.lax.cond(flag, compute, lambda: otherwise)


# -- scene ------------------------------------------------------------------------


MJCF = "iiwa14_reach.xml"


def asset_path(name: str = MJCF) -> Path:
    """A file of the top-level assets/: in the source tree, else where the wheel installed it."""
    source = Path(__file__).resolve().parents[2] / "assets" / name
    if source.is_file():  # a checkout or an editable install
        return source
    return Path(str(importlib.resources.files("kuka_mjx.assets") / name))  # a wheel: kuka_mjx/assets/


ASSET = asset_path()


def load_model() -> mujoco.MjModel:
    """The MJCF scene of assets/."""
    return mujoco.MjModel.from_xml_path(str(ASSET))


@dataclasses.dataclass(frozen=True)
class SceneIds:
    """Indices into MuJoCo arrays, read once from the model."""

    gripper: int
    fingertip: int
    nq_arm: int

    @classmethod
    def of(cls, model: mujoco.MjModel) -> SceneIds:
        return cls(
            gripper=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "gripper"),
            fingertip=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "fingertip"),
            nq_arm=pert.JOINTS,  # the arm's 7 hinges (encoder and gain errors are sized by it)
        )

    def read(self, data: Any) -> dict[str, Any]:
        """The poses the task reads, from MJX or C MuJoCo data alike."""
        n = self.nq_arm
        return {
            "gripper_pos": data.site_xpos[self.gripper],
            "gripper_rot": data.site_xmat[self.gripper].reshape(3, 3),
            "fingertip_pos": data.site_xpos[self.fingertip],
            "fingertip_rot": data.site_xmat[self.fingertip].reshape(3, 3),
            "joint_anchor": data.xanchor[:n],
            "joint_axis": data.xaxis[:n],
        }


@functools.lru_cache(maxsize=8)
def home_qpos(config: ReachConfig) -> np.ndarray:
    """Joint angles putting the fingertip at `home_fingertip`, gripper down.

    Solved once with the same DLS step the environment uses, starting from the
    original's joint pose, so the start pose is the paper's arm configuration moved to
    the original's start position.
    """
    model = load_model()
    data = mujoco.MjData(model)
    ids = SceneIds.of(model)
    q = np.array(PAPER_JOINTS)
    target = np.array(config.home_fingertip)
    # The damped pseudo-inverse lets the null-space pull leak a little into the task, so
    # the last iterations drop it to land exactly on the target.
    exact = dataclasses.replace(config, ik_nullspace_gain=0.0)
    for i in range(600):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        cfg = config if i < 300 else exact
        q = q + ik_joint_step(cfg, ids.read(data), target, 0.0, q, np.array(PAPER_JOINTS), np)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    err = np.linalg.norm(data.site_xpos[ids.fingertip] - target)
    if err > 1e-4:
        raise RuntimeError(f"home pose IK did not converge ({err:.2e} m)")
    return q


# -- task math, shared by MJX (xp=jnp) and C MuJoCo (xp=np) -------------------------------


def delay_line(history: Any, value: Any, delay: Any, t: Any, xp: Any) -> tuple[Any, Any]:
    """`value` enters the ring buffer `history` at step `t`; out comes the entry of step t - `delay`.

    `history` has MAX_DELAY + 1 rows and `delay` <= MAX_DELAY, so the entry read is never one
    written after it; before step `delay` of an episode it is what the reset put there (the reset
    observation; a zero action). With delay 0 the value comes back as it went in.
    """
    size = history.shape[0]
    if xp is np:
        history = history.copy()
        history[t % size] = value
    else:
        history = history.at[t % size].set(value)
    # Delay 0 selects `value` itself, not its copy read back. Where the select sits matters: on
    # the action (here) XLA compiles the undelayed path to the bit as before; a select on the
    # target, just before IK, changed the tiny run's rounding (tests/project/test_regression.py).
    return xp.where(delay == 0, value, history[(t - delay) % size]), history


def displacement(config: ReachConfig, action: Any, xp: Any) -> tuple[Any, Any]:
    """Commanded fingertip displacement (m) and yaw change (rad) for an action in [-1, 1]."""
    a = xp.clip(action, -1.0, 1.0)
    if config.action_mode == "full":
        return a[:3] * config.max_step, a[3] * config.max_yaw_step
    dxyz = xp.stack([a[0] * config.max_step, a[1] * config.max_step, -config.descend_step + 0.0 * a[0]])
    return dxyz, 0.0 * a[0]


def advance_target(config: ReachConfig, target: Any, target_yaw: Any, dxyz: Any, dyaw: Any, xp: Any) -> tuple[Any, Any]:
    """Accumulate the command into the fingertip target, clamped to the workspace."""
    lo = xp.asarray([config.workspace_x[0], config.workspace_y[0], config.workspace_z[0]])
    hi = xp.asarray([config.workspace_x[1], config.workspace_y[1], config.workspace_z[1]])
    target = xp.clip(target + dxyz, lo, hi)
    target_yaw = xp.clip(target_yaw + dyaw, -config.max_target_yaw, config.max_target_yaw)
    return target, target_yaw


def block_distance(config: ReachConfig, point: Any, block_pos: Any, block_yaw: Any, xp: Any) -> Any:
    """Distance from `point` to the surface of the block (0 inside it)."""
    local = ik.yaw_rotation(block_yaw, xp).T @ (point - block_pos)
    half = xp.asarray(config.block_half_extents)
    return xp.linalg.norm(local - xp.clip(local, -half, half))


def reward_fn(config: ReachConfig, distance: Any, xp: Any) -> tuple[Any, Any]:
    """The paper's reward: -1000 beyond 1 m, else -10 d - 1; +1000 on reaching (d < 8 mm)."""
    success = (distance < config.success_distance).astype(xp.float32)
    shaped = xp.where(
        distance > config.far_distance, config.far_reward, -config.distance_weight * distance - config.step_cost
    )
    return shaped + config.success_bonus * success, success


def sample_block(config: ReachConfig, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A fresh block pose: x, y and yaw uniform in the configured ranges."""
    lo = jnp.array([config.block_x[0], config.block_y[0], config.block_yaw[0]])
    hi = jnp.array([config.block_x[1], config.block_y[1], config.block_yaw[1]])
    x, y, yaw = jax.random.uniform(rng, (3,), minval=lo, maxval=hi)
    return jnp.stack([x, y, jnp.asarray(config.block_z, jnp.float32)]), yaw


def yaw_quat(yaw: Any, xp: Any = jnp) -> Any:
    """MuJoCo (w, x, y, z) quaternion of a rotation about z."""
    return xp.stack([xp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, xp.sin(yaw / 2)])
