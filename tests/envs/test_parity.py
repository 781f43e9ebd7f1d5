"""MJX (float32) and plain C MuJoCo (float64) run the same task: same start, same actions, same episode."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from kuka_mjx import perturbations as pert
from kuka_mjx.envs import ik
from kuka_mjx.envs.mujoco_reach import MujocoReach, robot_perturbation
from kuka_mjx.envs.reach import OBS_SIZE, ReachEnv, believed_pose

STEPS = 200
ROBOTS = pert.DEFAULT_ROBOTS


@functools.cache
def _reset_at(env):
    """jit of env.reset_perturbed with the block placed: one compile per env, shared by the tests."""
    return jax.jit(env.reset_perturbed)


def _twin_runs(
    env, env_reset, env_step, scenario: str, robot: int, x_action: float | None = None
) -> dict[str, np.ndarray]:
    """Fingertips, rewards, observations and dones of both simulators over STEPS fixed actions."""
    sim = MujocoReach(env.config, scenario, robot, robots=ROBOTS)
    sim.reset(seed=7)
    # The same start: this robot's perturbation and C MuJoCo's block pose in an MJX reset.
    p = jax.tree.map(lambda x: x[robot], pert.scenario(scenario, ROBOTS).stacked(OBS_SIZE))
    state = _reset_at(env)(jax.random.PRNGKey(0), p, jnp.asarray(sim.block_pos), jnp.asarray(sim.block_yaw))
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (STEPS, env.action_size)).astype(np.float32)
    if x_action is not None:
        actions[:, 0] = x_action
    keys = ("tip_mjx", "tip_mj", "r_mjx", "r_mj", "obs_mjx", "obs_mj", "d_mjx", "d_mj", "tgt_mjx", "tgt_mj")
    out: dict[str, list] = {k: [] for k in keys}
    for a in actions:
        state = env_step(state, jnp.asarray(a))
        obs, reward, done, _ = sim.step(a)
        out["tip_mjx"].append(np.asarray(env.fingertip(state)))  # the true fingertip (issue 13's kinds)
        out["tip_mj"].append(sim.fingertip)
        out["r_mjx"].append(float(state.reward))
        out["r_mj"].append(reward)
        out["obs_mjx"].append(np.asarray(state.obs))
        out["obs_mj"].append(obs)
        out["d_mjx"].append(float(state.done))
        out["d_mj"].append(float(done))
        out["tgt_mjx"].append(np.asarray(state.info["target"]))
        out["tgt_mj"].append(sim.target.copy())
    out["actions"] = list(actions)
    return {k: np.asarray(v) for k, v in out.items()}


def _assert_twins_agree(run: dict[str, np.ndarray]) -> None:
    # 10 um: float32 MJX against float64 C MuJoCo accumulates ~4 um of joint-angle rounding
    # over 200 steps on the original-speed arm (measured; ~1 um at rated speeds).
    tip_err = np.linalg.norm(run["tip_mjx"] - run["tip_mj"], axis=1)
    assert tip_err.max() < 1e-5, f"fingertips differ by up to {tip_err.max():.2e} m"
    assert np.abs(run["r_mjx"] - run["r_mj"]).max() < 1e-3
    assert np.abs(run["obs_mjx"] - run["obs_mj"]).max() < 1e-4
    np.testing.assert_array_equal(run["d_mjx"], run["d_mj"])
    # The comparison means something only if the arm really travelled.
    assert np.linalg.norm(run["tip_mj"] - run["tip_mj"][0], axis=1).max() > 0.03


# Deterministic perturbations only: IV/OV noise comes from jax keys in MJX, numpy here.
@pytest.mark.parametrize("scenario, robot", [("base", 0), ("OF5", ROBOTS - 1), ("IF5", ROBOTS - 1)])
def test_mjx_and_mujoco_agree_over_200_steps(env, env_reset, env_step, scenario, robot):
    assert env.config.arm == "kinematic"
    _assert_twins_agree(_twin_runs(env, env_reset, env_step, scenario, robot))


def test_dynamic_arm_twins_agree_over_200_steps(dynamic_env):
    """The MuJoCo-servo arm (--arm dynamic) at the real arm's rated joint speeds."""
    env = dynamic_env
    _assert_twins_agree(_twin_runs(env, env.jit_reset, env.jit_step, "OF5", ROBOTS - 1))


M = pert.DEFAULT_MAGNITUDE


def test_iv_noise_is_drawn_alike_in_both_simulators(env, env_reset, env_step):
    """IV: the physics stays the twins' (observation noise does not move the arm) and both draw
    U[m, 2m] per element: their observations differ by a difference of two such draws."""
    run = _twin_runs(env, env_reset, env_step, "IV5", ROBOTS - 1)
    assert np.linalg.norm(run["tip_mjx"] - run["tip_mj"], axis=1).max() < 1e-3
    diff = run["obs_mjx"] - run["obs_mj"]
    assert np.abs(diff).max() <= M + 1e-4  # |U[m, 2m] - U[m, 2m]| <= m
    assert abs(diff.mean()) < 0.1 * M  # same distribution: a one-sided draw would shift this by ~m
    assert diff.std() > 0.2 * M  # and noise really is drawn in both (std of the difference: m / sqrt(6))


def test_ov_noise_is_drawn_alike_in_both_simulators(env, env_reset, env_step):
    """OV: each simulator's commanded x step exceeds the action's by U[m, 2m], y and z not at all."""
    # OV pushes +x every step; commanding -x as hard as possible keeps the target off the
    # workspace bound for a few dozen steps, the ones checked.
    run = _twin_runs(env, env_reset, env_step, "OV5", ROBOTS - 1, x_action=-1.0)
    cfg = env.config
    lo = np.array([cfg.workspace_x[0], cfg.workspace_y[0], cfg.workspace_z[0]])
    hi = np.array([cfg.workspace_x[1], cfg.workspace_y[1], cfg.workspace_z[1]])
    commanded = np.clip(run["actions"][:, :3], -1, 1) * cfg.max_step
    for sim in ("mjx", "mj"):
        tgt = run[f"tgt_{sim}"]
        step = np.diff(tgt, axis=0)
        free = np.all((tgt[1:] > lo + 1e-6) & (tgt[1:] < hi - 1e-6) & (tgt[:-1] > lo) & (tgt[:-1] < hi), axis=1)
        assert free.sum() > 20, f"{sim}: the target sat on the workspace bound too often to check"
        noise = (step - commanded[1:])[free]
        assert np.all((noise[:, 0] >= M - 1e-5) & (noise[:, 0] <= 2 * M + 1e-5)), sim
        np.testing.assert_allclose(noise[:, 1:], 0.0, atol=1e-6)
        assert abs(noise[:, 0].mean() - 1.5 * M) < 0.2 * M, sim


def test_fingertip_jacobian_is_mujocos():
    """ik.site_jacobian on xanchor/xaxis, as MujocoReach uses it, equals mj_jacSite."""
    sim = MujocoReach(seed=0)
    m, d = sim.model, sim.data
    rng = np.random.default_rng(1)
    for _ in range(5):
        sim.step(rng.uniform(-1, 1, 4))
        s = sim.ids.read(d)
        jac = ik.site_jacobian(s["fingertip_pos"], s["joint_anchor"], s["joint_axis"], np)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_comPos(m, d)  # mj_jacSite reads the com frames; the kinematic arm's step skips them
        mujoco.mj_jacSite(m, d, jacp, jacr, sim.ids.fingertip)
        np.testing.assert_allclose(jac, np.vstack([jacp, jacr])[:, : sim.ids.nq_arm], atol=1e-12)


def test_reset_seeds_blocks_and_clean_and_perturbed_robots_alike():
    cfg = MujocoReach(seed=0).config
    clean, noisy = MujocoReach(scenario="IV5", robot=0, seed=3), MujocoReach(scenario="IV5", robot=ROBOTS - 1, seed=3)
    assert noisy.kind == "IV" and clean.kind == "clean"
    for episode in range(3):
        o_clean, o_noisy = clean.reset(), noisy.reset()
        np.testing.assert_array_equal(clean.block_pos, noisy.block_pos)
        assert cfg.block_x[0] <= clean.block_pos[0] <= cfg.block_x[1]
        assert cfg.block_y[0] <= clean.block_pos[1] <= cfg.block_y[1]
        assert cfg.block_yaw[0] <= clean.block_yaw <= cfg.block_yaw[1]
        for _ in range(3 + episode):  # IV noise leaves the physics alone: same states, noisy obs
            o_clean, *_ = clean.step(np.zeros(4))
            o_noisy, *_ = noisy.step(np.zeros(4))
            noise = o_noisy - o_clean
            assert np.all((noise >= 0.005 - 1e-12) & (noise <= 0.01 + 1e-12))
    same = MujocoReach(scenario="IV5", robot=0, seed=3)
    np.testing.assert_array_equal(same.reset(seed=11), MujocoReach(seed=99).reset(seed=11))


def test_robot_out_of_range_and_unknown_scenario():
    with pytest.raises(ValueError, match="out of range"):
        robot_perturbation("IV5", 30, robots=30)
    with pytest.raises(ValueError, match="unknown scenario"):
        robot_perturbation("XX5", 0)


# -- issue 13's kinds: MJX simulates the robot's belief and derives the truth, C MuJoCo the other
# way round (its arm base really moved for BF, its joints at their true angles), so agreement
# checks both formulations of each kind.


@pytest.mark.parametrize("scenario", ["EF5", "GF5", "GW5", "BF5", "DI5", "DO5", "IF5+EF5+GF5+BF5+DI5+DO5+OF5"])
def test_new_kinds_twins_agree_over_200_steps(env, env_reset, env_step, scenario):
    _assert_twins_agree(_twin_runs(env, env_reset, env_step, scenario, ROBOTS - 1))


def test_believed_pose_is_mujocos_kinematics_at_the_readings():
    """reach.believed_pose (7 rotations about the joint axes) equals mj_kinematics at q + delta."""
    sim = MujocoReach(seed=0)
    m, d = sim.model, sim.data
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = sim.home_qpos + rng.uniform(-0.5, 0.5, 7)
        delta = rng.uniform(-0.3, 0.3, 7)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        believed = believed_pose({k: np.array(v) for k, v in sim.ids.read(d).items()}, delta, np)
        d.qpos[:7] = q + delta
        mujoco.mj_kinematics(m, d)
        for k, v in sim.ids.read(d).items():
            np.testing.assert_allclose(believed[k], v, atol=1e-12, err_msg=k)


def test_ev_readings_are_drawn_alike_in_both_simulators(env, env_reset, env_step):
    """EV: both draw each step's encoder error from U[m, 2m] per joint (MJX from jax keys, C MuJoCo
    from its Generator), so the twins differ only by that noise's effect (the arm chases it)."""
    run = _twin_runs(env, env_reset, env_step, "EV5", ROBOTS - 1)
    assert np.linalg.norm(run["tip_mjx"] - run["tip_mj"], axis=1).max() < 5e-3
    errors = {"mjx": [], "mj": []}
    sim = MujocoReach(env.config, "EV5", ROBOTS - 1, robots=ROBOTS, seed=3)
    state = _reset_at(env)(jax.random.PRNGKey(3), jax.tree.map(lambda x: x[-1], pert.scenario("EV5").stacked(9)))
    for _ in range(30):
        state = env_step(state, jnp.zeros(env.action_size))
        sim.step(np.zeros(env.action_size))
        errors["mjx"].append(np.asarray(state.info["encoder_error"]))
        errors["mj"].append(sim.encoder_error.copy())
    for e in map(np.asarray, errors.values()):
        assert np.all((e >= M - 1e-7) & (e <= 2 * M + 1e-7)) and abs(e.mean() - 1.5 * M) < 0.2 * M
        assert e.std() > 0.2 * M  # drawn anew every step (std of U[m, 2m]: m / sqrt(12) = 0.29 m)


def test_gv_scales_each_joint_within_its_range_in_both_simulators(env, env_reset_perturbed, env_step):
    """GV: one step of a GV robot against a clean one from the same state moves each joint
    (1 + U[m, 2m]) x as far, in MJX and in C MuJoCo (joints below the speed cap)."""
    m = pert.KIND_TABLE[pert.KINDS.index("GV")].default
    action = np.array([0.3, -0.2, 0.2, 0.1], np.float32)
    cap = 0.99 * np.asarray(env.config.max_joint_speed) * env.mj_model.opt.timestep
    ratios = []
    moved = []
    for robot in (0, ROBOTS - 1):  # seeded alike: the same block, the clean one draws zero-width noise
        sim = MujocoReach(env.config, "GV5", robot, robots=ROBOTS, seed=5)
        q0 = sim.data.qpos[:7].copy()
        sim.step(action)
        moved.append(sim.data.qpos[:7] - q0)
    dq_clean, dq = moved
    ratios.append((dq / dq_clean)[np.abs(dq) < cap])
    perts = pert.scenario("GV5").stacked(OBS_SIZE)
    states = [env_reset_perturbed(jax.random.PRNGKey(5), jax.tree.map(lambda x, r=r: x[r], perts)) for r in (0, -1)]
    q0 = np.asarray(states[0].pipeline_state.qpos)
    dq_clean, dq = (np.asarray(env_step(s, jnp.asarray(action)).pipeline_state.qpos) - q0 for s in states)
    ratios.append((dq / dq_clean)[np.abs(dq) < cap])
    for r in ratios:
        assert r.size >= 4 and np.all((r > 1 + m - 1e-4) & (r < 1 + 2 * m + 1e-4)) and r.std() > 1e-3, r


@pytest.fixture(scope="module")
def history_env():
    """The reach task with the "history" observation (issue 12): 9 sensed + last action + displacement."""
    from kuka_mjx.envs.reach import ReachConfig

    env = ReachEnv(ReachConfig(observation="history"))
    return env, jax.jit(env.step)


@pytest.mark.parametrize("scenario, robot", [("OF5", ROBOTS - 1), ("DI2", ROBOTS - 1)])
def test_history_observation_twins_agree_and_follow_its_formula(history_env, scenario, robot):
    env, step = history_env
    assert env.observation_size == 9 + env.action_size + 3
    run = _twin_runs(env, None, step, scenario, robot)
    _assert_twins_agree(run)  # the 16 observations too, in both simulators
    obs, actions = run["obs_mjx"], run["actions"]
    # The last action as sent (clipped), and the sensed gripper's displacement since the step before.
    np.testing.assert_allclose(obs[:, 9:13], np.clip(actions, -1.0, 1.0), atol=1e-7)
    np.testing.assert_allclose(obs[1:, 13:16], obs[1:, :3] - obs[:-1, :3], atol=1e-6)
    p = jax.tree.map(lambda x: x[robot], pert.scenario(scenario, ROBOTS).stacked(OBS_SIZE))
    at_reset = _reset_at(env)(jax.random.PRNGKey(0), p).obs
    sim = MujocoReach(env.config, scenario, robot, robots=ROBOTS)
    for first in (np.asarray(at_reset), sim.reset(seed=1)):  # nothing sent yet, nothing moved
        assert first.shape == (16,) and not first[9:].any()


@pytest.mark.parametrize("scenario, robot", [("OF5", ROBOTS - 1), ("IF5", ROBOTS - 1), ("IF5", 0)])
def test_oracle_observation_is_the_true_error_in_both_simulators(scenario, robot):
    from kuka_mjx.envs.reach import ReachConfig

    env = ReachEnv(ReachConfig(observation="oracle"))
    assert env.observation_size == 9 + 3 + 9
    run = _twin_runs(env, None, jax.jit(env.step), scenario, robot)
    _assert_twins_agree(run)
    p = jax.tree.map(lambda x: np.asarray(x[robot]), pert.scenario(scenario, ROBOTS).stacked(OBS_SIZE))
    expected = np.concatenate([p.act_offset, p.obs_offset])  # fixed kinds: the offsets themselves
    np.testing.assert_allclose(run["obs_mjx"][:, 9:], np.broadcast_to(expected, (STEPS, 12)), atol=1e-9)
    assert (np.abs(expected).max() > 0) == (robot == ROBOTS - 1)  # the perturbed robot's, a clean one's 0


def test_group_observation_flags_the_perturbed_robots_in_both_simulators():
    """The "group" observation is the 9 sensed values and 1 on a robot that carries an error, 0 on a
    clean one, every step, the same in MJX and C MuJoCo (BF: an error the oracle does not carry)."""
    from kuka_mjx.envs.reach import ReachConfig

    env = ReachEnv(ReachConfig(observation="group"))
    assert env.observation_size == 9 + 1
    run = _twin_runs(env, None, jax.jit(env.step), "BF5", ROBOTS - 1)  # the scenario perturbs the last 5
    _assert_twins_agree(run)
    np.testing.assert_array_equal(run["obs_mjx"][:, 9], np.ones(STEPS))
    p = jax.tree.map(lambda x: x[0], pert.scenario("BF5", ROBOTS).stacked(OBS_SIZE))
    at_reset = _reset_at(env)(jax.random.PRNGKey(0), p).obs
    clean = MujocoReach(env.config, "BF5", 0, robots=ROBOTS).reset(seed=1)
    assert float(at_reset[9]) == clean[9] == 0.0


def test_calibration_observation_reads_the_kinematic_error_in_both_simulators():
    """The "calibration" observation is the 9 sensed values and, all episode long, where the
    fingertip truly was at the start pose less where the robot's kinematics put it: the base offset
    under BF, the encoders' displacement of the fingertip under EF, 0 on a clean robot, the same
    in MJX and C MuJoCo; the check's noise is drawn afresh each episode with the configured sd."""
    from kuka_mjx.envs.reach import ReachConfig

    env = ReachEnv(ReachConfig(observation="calibration", calibration_noise=0.0))
    assert env.observation_size == 9 + 3
    step = jax.jit(env.step)
    for scenario in ("BF5", "EF5"):
        run = _twin_runs(env, None, step, scenario, ROBOTS - 1)  # the scenario perturbs the last 5
        _assert_twins_agree(run)
        reading = run["obs_mjx"][:, 9:]
        np.testing.assert_array_equal(reading, np.broadcast_to(reading[0], reading.shape))  # made once
        np.testing.assert_allclose(run["obs_mj"][:, 9:], reading, atol=1e-6)
        p = jax.tree.map(lambda x: x[ROBOTS - 1], pert.scenario(scenario, ROBOTS).stacked(OBS_SIZE))
        if scenario == "BF5":
            np.testing.assert_allclose(reading[0], p.base_offset, atol=1e-7)
        else:  # 5 mrad on every joint moves the fingertip by millimetres
            assert 1e-3 < np.linalg.norm(reading[0]) < 5e-2
    clean = jax.tree.map(lambda x: x[0], pert.scenario("BF5", ROBOTS).stacked(OBS_SIZE))
    assert np.all(np.asarray(_reset_at(env)(jax.random.PRNGKey(0), clean).obs[9:]) == 0.0)
    # Per-robot offsets: each robot reads its own offset, in both simulators.
    own = pert.scenario("BF5", ROBOTS, offsets="per-robot").stacked(OBS_SIZE)
    read = {}
    for robot in (ROBOTS - 5, ROBOTS - 2):  # robots whose signs differ (perturbations.offset_signs)
        p = jax.tree.map(lambda x, i=robot: x[i], own)
        read[robot] = np.asarray(_reset_at(env)(jax.random.PRNGKey(0), p).obs[9:])
        np.testing.assert_allclose(read[robot], p.base_offset, atol=1e-7)
        sim = MujocoReach(env.config, "BF5", robot, robots=ROBOTS, offsets="per-robot")
        np.testing.assert_allclose(sim.reset(seed=1)[9:], read[robot], atol=1e-6)
    assert not np.allclose(read[ROBOTS - 5], read[ROBOTS - 2])

    noisy = ReachEnv(ReachConfig(observation="calibration"))
    readings = jax.jit(jax.vmap(noisy.reset_perturbed, (0, None)))(jax.random.split(jax.random.PRNGKey(1), 400), clean)
    sd = np.asarray(readings.obs[:, 9:]).std(axis=0)
    np.testing.assert_allclose(sd, noisy.config.calibration_noise, rtol=0.15)  # 400 draws: sd within ~7 %
    assert "calibration" in noisy.episode_fields  # a new episode makes a new check


def test_last_reach_observation_carries_each_reach_s_end_into_the_next_episode():
    """The "last-reach" observation is the 9 sensed values and the calibration reading taken where
    the robot's previous reach ended: zero in a robot's first episode, then, all the next episode
    long, the measured less the believed fingertip at the pose the last one ended in (not the start
    pose: EF's reading moves with the pose), the same in MJX (auto-reset) and C MuJoCo; 0 on a
    clean robot. Evaluation plays one unscored episode first, so the scored one starts with it."""
    from kuka_mjx.envs.episodes import scored_start
    from kuka_mjx.envs.reach import ReachConfig
    from kuka_mjx.envs.wrappers import RobotBatch, training_env

    steps = 25
    env = ReachEnv(ReachConfig(observation="last-reach", calibration_noise=0.0, max_episode_steps=steps))
    assert env.observation_size == 9 + 3
    assert env.memory_fields == ("last_reach",) and "last_reach" not in env.episode_fields
    every = pert.scenario("EF5", ROBOTS, magnitude=0.1).stacked(OBS_SIZE)
    two = jax.tree.map(lambda x: x[jnp.array([0, ROBOTS - 1])], every)  # a clean robot, a perturbed one
    batch = training_env(env, two)
    step = jax.jit(batch.step)
    state = jax.jit(batch.reset)(jax.random.PRNGKey(0))
    action = jnp.array([[1.0, 0.6, -1.0, 0.0]] * 2)  # 12 cm in 25 steps: the reach ends far from the start
    tails = [np.asarray(state.obs[:, 9:])]
    for _ in range(2 * steps - 1):
        state = step(state, action)
        tails.append(np.asarray(state.obs[:, 9:]))
    tails = np.stack(tails)  # [t, robot, 3]: t = 0 .. steps-1 the first episode, then the second's
    assert np.all(tails[:steps] == 0.0)
    reading = tails[steps, 1]
    np.testing.assert_array_equal(tails[steps:, 1], np.broadcast_to(reading, tails[steps:, 1].shape))
    np.testing.assert_allclose(tails[steps:, 0], 0.0, atol=1e-6)

    sim = MujocoReach(env.config, "EF5", ROBOTS - 1, 0.1, robots=ROBOTS)
    first = sim.reset(seed=3)
    assert np.all(first[9:] == 0.0)
    for _ in range(steps):
        obs, _, done, _ = sim.step(np.asarray(action[1]))
        assert np.all(obs[9:] == 0.0)  # the episode's own observation keeps the last reach's (none)
    assert done
    np.testing.assert_allclose(sim.reset()[9:], reading, atol=1e-5)
    at_start = MujocoReach(ReachConfig(observation="calibration", calibration_noise=0.0), "EF5", ROBOTS - 1, 0.1)
    assert np.linalg.norm(at_start.reset(seed=3)[9:] - reading) > 1e-3  # the pose the reading is taken at matters

    start = jax.jit(lambda rng: scored_start(RobotBatch(env, two), rng, lambda s: action))(jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.asarray(start.obs[1, 9:]), reading, atol=1e-6)
    np.testing.assert_allclose(np.asarray(start.info["last_reach"][1]), reading, atol=1e-6)
    assert int(start.info["steps"][1]) == 0  # a fresh episode, remembering the last


def test_unscored_episodes_decide_which_reach_is_scored():
    """`scored_start(..., unscored=N)` starts the scored episode from what the N-th unscored one
    left: with none, the blind first reach (no reading); with two, the third, whose reading comes
    from where the second ended, not the first. A controller that moves one way while it has no
    reading and the other once it has one makes the first two reaches end apart."""
    from kuka_mjx.envs.episodes import scored_start
    from kuka_mjx.envs.reach import ReachConfig
    from kuka_mjx.envs.wrappers import RobotBatch, training_env

    steps = 25
    env = ReachEnv(ReachConfig(observation="last-reach", calibration_noise=0.0, max_episode_steps=steps))
    every = pert.scenario("EF5", ROBOTS, magnitude=0.1).stacked(OBS_SIZE)
    two = jax.tree.map(lambda x: x[jnp.array([0, ROBOTS - 1])], every)  # a clean robot, a perturbed one
    blind, read = jnp.array([1.0, 0.6, -1.0, 0.0]), jnp.array([-1.0, -0.6, -1.0, 0.0])

    def act(state):
        has_reading = jnp.abs(state.obs[:, OBS_SIZE:]).sum(-1, keepdims=True) > 0
        return jnp.where(has_reading, read, blind)

    batch = training_env(env, two)  # the same controller auto-reset: the reading each episode starts with
    step = jax.jit(lambda s: batch.step(s, act(s)))
    state = jax.jit(batch.reset)(jax.random.PRNGKey(0))
    starts = []
    for t in range(2 * steps + 1):
        if t % steps == 0:
            starts.append(np.asarray(state.obs[1, OBS_SIZE:]))
        state = step(state)
    first_end, second_end = starts[1], starts[2]
    assert np.linalg.norm(first_end - second_end) > 1e-3  # the two reaches ended apart

    for unscored, expected in ((0, np.zeros(3)), (1, first_end), (2, second_end)):
        start = jax.jit(lambda rng, n=unscored: scored_start(RobotBatch(env, two), rng, act, n))(jax.random.PRNGKey(1))
        np.testing.assert_allclose(np.asarray(start.obs[1, OBS_SIZE:]), expected, atol=1e-6)
        np.testing.assert_allclose(np.asarray(start.obs[0, OBS_SIZE:]), 0.0, atol=1e-6)  # a clean robot reads 0
    with pytest.raises(ValueError, match="unscored"):
        scored_start(RobotBatch(env, two), jax.random.PRNGKey(1), act, -1)
