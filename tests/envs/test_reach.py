"""The reach task: IK, reward, termination, resets, perturbations as data."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach import OBS_SIZE, ReachConfig, reward_fn

N = 4  # robots in batch tests


def fingertip(env, state):
    return np.asarray(state.pipeline_state.site_xpos[..., env.ids.fingertip, :])


def test_ik_tracks_commanded_displacement(env, env_reset, env_step):
    state = env_reset(jax.random.PRNGKey(0))
    start = fingertip(env, state)
    for _ in range(20):  # 20 x dx = +1 commands +0.1 m
        state = env_step(state, jnp.array([1.0, 0.0, 0.0, 0.0]))
    # The joints' 0.35 rad/s caps lag the target, and capping each joint on its own bends the
    # path (the fingertip first dips ~6 cm): ~300 steps to arrive, as the original's arm.
    for _ in range(400):
        state = env_step(state, jnp.zeros(4))
    moved = fingertip(env, state) - start
    assert moved[0] == pytest.approx(0.1, rel=0.1)
    assert abs(moved[1]) < 0.01 and abs(moved[2]) < 0.01
    # orientation held gripper-down: yaw, pitch, roll of the observation stay ~0
    assert np.all(np.abs(np.asarray(state.obs[3:6])) < 0.02)


def test_reward_at_known_distances():
    cfg = ReachConfig()
    for d, expected in ((0.5, -6.0), (1.5, -1000.0), (0.1, -2.0), (0.005, -1.05 + 1000.0)):
        r, _ = reward_fn(cfg, jnp.asarray(d), jnp)
        assert float(r) == pytest.approx(expected, abs=1e-4)


def test_reaching_the_block_terminates_with_bonus(env, env_reset, env_step):
    state = env_reset(jax.random.PRNGKey(1))
    tip = jnp.asarray(fingertip(env, state))
    # put the block right under the fingertip: the next step is within 8 mm
    state = state.replace(info={**state.info, "block_pos": tip - jnp.array([0.0, 0.0, 0.031])})
    state = env_step(state, jnp.zeros(4))
    assert float(state.done) == 1.0 and float(state.info["truncation"]) == 0.0
    assert float(state.metrics["success"]) == 1.0
    assert float(state.reward) > 990.0


def test_time_limit_is_a_truncation(env, env_reset, env_step):
    state = env_reset(jax.random.PRNGKey(2))
    state = state.replace(info={**state.info, "steps": jnp.asarray(env.config.max_episode_steps - 1, jnp.int32)})
    state = env_step(state, jnp.zeros(4))
    assert float(state.done) == 1.0 and float(state.info["truncation"]) == 1.0
    assert float(state.reward) < 0


def test_finished_episodes_restart_with_fresh_block_poses(env, batch_reset, batch_step):
    perts = pert.scenario("base", robots=N).stacked(OBS_SIZE)
    state = batch_reset(jax.random.PRNGKey(3), perts)
    poses = [np.asarray(state.info["block_pos"])]
    for _ in range(3):
        last = jnp.full(N, env.config.max_episode_steps - 1, jnp.int32)
        state = batch_step(state.replace(info={**state.info, "steps": last}), jnp.zeros((N, 4)))
        assert np.all(np.asarray(state.done) == 1.0)
        assert np.all(np.asarray(state.info["steps"]) == 0)
        poses.append(np.asarray(state.info["block_pos"]))
    poses = np.stack(poses)  # (episodes, robots, 3)
    for robot in range(N):
        xy = poses[:, robot, :2]
        assert len({tuple(np.round(p, 6)) for p in xy}) == len(xy), "an episode reused a block pose"
    cfg = env.config
    assert np.all((poses[..., 0] >= cfg.block_x[0]) & (poses[..., 0] <= cfg.block_x[1]))
    assert np.all((poses[..., 1] >= cfg.block_y[0]) & (poses[..., 1] <= cfg.block_y[1]))


def test_nonfinite_robot_is_reset_alone(batch_reset, batch_step):
    perts = pert.scenario("base", robots=N).stacked(OBS_SIZE)
    state = batch_reset(jax.random.PRNGKey(4), perts)
    data = state.pipeline_state
    # qpos: the kinematic arm recomputes qvel from it every step, so a nan there would not last.
    state = state.replace(pipeline_state=data.replace(qpos=data.qpos.at[2].set(jnp.nan)))
    state = batch_step(state, jnp.zeros((N, 4)))
    assert np.asarray(state.metrics["nonfinite"]).tolist() == [0.0, 0.0, 1.0, 0.0]
    assert np.isfinite(np.asarray(state.obs)).all() and np.isfinite(np.asarray(state.reward)).all()
    assert np.isfinite(np.asarray(state.pipeline_state.qpos)).all()
    assert float(state.info["truncation"][2]) == 1.0 and float(state.reward[2]) == 0.0


def _one_step_each(env_reset_perturbed, env_step, kinds):
    """Same key for every robot, so only the perturbation differs between them."""
    perts = jax.tree.map(
        lambda *x: jnp.stack(x),
        *[pert.clean(OBS_SIZE) if k == "clean" else pert.make(k, 0.005, OBS_SIZE) for k in kinds],
    )
    key = jax.random.PRNGKey(5)
    states = jax.vmap(lambda p: env_reset_perturbed(key, p))(perts)
    obs0 = np.asarray(states.obs)
    states = jax.vmap(env_step)(states, jnp.zeros((len(kinds), 4)))
    return obs0, states


def test_input_perturbations_shift_all_nine_observations(env_reset_perturbed, env_step):
    obs0, states = _one_step_each(env_reset_perturbed, env_step, ["clean", "IF", "IV", "OF"])
    diff = obs0 - obs0[0]
    np.testing.assert_allclose(diff[1], 0.005, atol=1e-6)  # IF: +0.005 on all 9
    assert np.all((diff[2] >= 0.005 - 1e-6) & (diff[2] <= 0.01 + 1e-6))  # IV: U[0.005, 0.01]
    assert len(np.unique(np.round(diff[2], 7))) > 1  # drawn per element
    np.testing.assert_allclose(diff[3], 0.0, atol=1e-7)  # OF does not touch observations
    # the reward sees the true state: input errors leave it unchanged
    r = np.asarray(states.reward)
    assert r[1] == pytest.approx(r[0], abs=1e-5) and r[2] == pytest.approx(r[0], abs=1e-5)


def test_output_perturbations_shift_commanded_x_only(env_reset_perturbed, env_step):
    _, states = _one_step_each(env_reset_perturbed, env_step, ["clean", "OF", "OV", "IF"])
    target = np.asarray(states.info["target"])
    d = target - target[0]
    assert d[1, 0] == pytest.approx(0.005, abs=1e-6) and np.allclose(d[1, 1:], 0.0, atol=1e-7)
    assert 0.005 - 1e-6 <= d[2, 0] <= 0.01 + 1e-6 and np.allclose(d[2, 1:], 0.0, atol=1e-7)
    np.testing.assert_allclose(d[3], 0.0, atol=1e-7)


def test_scenario_switch_does_not_recompile(batch_reset, batch_step):
    state_a = batch_reset(jax.random.PRNGKey(6), pert.scenario("IF2", robots=N).stacked(OBS_SIZE))
    state_b = batch_reset(jax.random.PRNGKey(6), pert.scenario("OV3", robots=N).stacked(OBS_SIZE))
    batch_step(state_a, jnp.zeros((N, 4)))
    size = batch_step._cache_size()
    out_b = batch_step(state_b, jnp.zeros((N, 4)))
    assert batch_step._cache_size() == size
    # ...and the switch took effect: OV robots' targets moved in x, the clean one's did not
    target = np.asarray(out_b.info["target"])
    assert target[0, 0] == pytest.approx(env_home_x(), abs=1e-6)
    assert np.all(target[1:, 0] > env_home_x() + 0.004)


def env_home_x() -> float:
    return ReachConfig().home_fingertip[0]


def test_workspace_clamps_the_target_and_lets_it_come_back(env, env_reset, env_step):
    """Pushing +x, -y and -z for long enough parks the target on those workspace bounds (not
    beyond); the first step back leaves each bound at once (no wind-up past it)."""
    cfg = env.config
    state = env_reset(jax.random.PRNGKey(8))
    push = jnp.array([1.0, -1.0, -1.0, 0.0])
    for _ in range(150):  # 150 x 5 mm: further than any side of the workspace from home
        state = env_step(state, push)
    target = np.asarray(state.info["target"])
    np.testing.assert_allclose(target, [cfg.workspace_x[1], cfg.workspace_y[0], cfg.workspace_z[0]], atol=1e-6)
    back = np.asarray(env_step(state, -push).info["target"])
    np.testing.assert_allclose(back - target, [-cfg.max_step, cfg.max_step, cfg.max_step], atol=1e-6)


def test_dynamic_arm_joint_speed_cap_holds_and_binds(dynamic_env):
    """Dynamic arm: joint targets move at most max_joint_speed x dt per physics step; a full-speed
    command asks for more, so the cap is what limits it (the whole step is scaled, keeping its
    direction). The kinematic arm's per-joint cap: tests/envs/test_arm.py."""
    env, env_reset, env_step = dynamic_env, dynamic_env.jit_reset, dynamic_env.jit_step
    cap = np.asarray(env.config.max_joint_speed) * env.mj_model.opt.timestep
    state = env_reset(jax.random.PRNGKey(9))
    ratios = []
    for _ in range(15):
        before = np.asarray(state.pipeline_state.ctrl)
        state = env_step(state, jnp.array([1.0, 1.0, -1.0, 1.0]))
        ratios.append(np.abs(np.asarray(state.pipeline_state.ctrl) - before) / cap)
    ratios = np.asarray(ratios)
    assert ratios.max() <= 1.0 + 1e-4, f"a joint moved {ratios.max():.3f} x its speed cap"
    assert ratios.max(axis=1).min() > 0.99, "the cap did not bind on every step of a full-speed command"
