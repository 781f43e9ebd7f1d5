"""Issue 13's perturbation kinds through the env's real API: encoder offsets, latency, actuator gain,
base calibration. Each runs a clean robot and a perturbed one from the same state, with the same
actions, and checks the kind's formula (the session's compiled reset and step serve them all)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kuka_mjx import perturbations as pert
from kuka_mjx.envs import ik
from kuka_mjx.envs.reach import OBS_SIZE, block_distance

M = pert.DEFAULT_MAGNITUDE


def _robot(kind: str, magnitude: float | None = None) -> pert.Perturbation:
    return pert.scenario(f"{kind}1", robots=1, magnitude=magnitude).stacked(OBS_SIZE)


def _pair(env_reset_perturbed, kind, magnitude=None, key=0):
    """Fresh episodes of a clean and a perturbed robot from the same key: same block, same draws."""
    rng = jax.random.PRNGKey(key)
    clean = env_reset_perturbed(rng, jax.tree.map(lambda x: x[0], pert.scenario("base", robots=1).stacked(OBS_SIZE)))
    other = env_reset_perturbed(rng, jax.tree.map(lambda x: x[0], _robot(kind, magnitude)))
    return clean, other


def _roll(env_step, state, actions):
    out = []
    for a in actions:
        state = env_step(state, jnp.asarray(a))
        out.append(state)
    return out


def _tip_jacobian(env, state) -> np.ndarray:
    s = env.ids.read(state.pipeline_state)
    return np.asarray(ik.site_jacobian(s["fingertip_pos"], s["joint_anchor"], s["joint_axis"]))[:3]


def test_encoder_offset_moves_the_true_fingertip_by_the_jacobians_amount(env, env_reset_perturbed, env_step):
    """EF: the arm believes joint i is at q_i + m. Its IK and observation use the readings, so it
    holds the *believed* fingertip on target; the true one sits J(q) (-m, ..., -m) away."""
    clean, ef = _pair(env_reset_perturbed, "EF")
    np.testing.assert_array_equal(np.asarray(ef.obs), np.asarray(clean.obs))  # it sees what a clean robot sees
    states = _roll(env_step, ef, np.zeros((30, env.action_size), np.float32))
    delta = np.full(7, M)
    for state in (ef, states[-1]):
        believed = np.asarray(state.pipeline_state.site_xpos[env.ids.fingertip])
        predicted = -_tip_jacobian(env, state) @ delta
        moved = np.asarray(env.fingertip(state)) - believed
        assert np.linalg.norm(predicted) > 2e-3  # a few millimetres: a real effect
        np.testing.assert_allclose(moved, predicted, atol=0.05 * np.linalg.norm(predicted))
    # The believed fingertip held still: the true one is off by the same amount all along.
    np.testing.assert_allclose(np.asarray(env.fingertip(states[-1])), np.asarray(env.fingertip(ef)), atol=1e-5)
    _reward_reads_the_true_fingertip(env, states)
    # Whatever it is told, it keeps seeing what a clean robot sees (docs/dose: no observation of its
    # own tells an EF robot from a clean one).
    actions = np.random.default_rng(1).uniform(-1, 1, (10, env.action_size)).astype(np.float32)
    for a, b in zip(_roll(env_step, clean, actions), _roll(env_step, ef, actions)):  # float32 rounding apart
        np.testing.assert_allclose(np.asarray(b.obs), np.asarray(a.obs), atol=1e-6)


def _reward_reads_the_true_fingertip(env, states) -> None:
    """The reward's distance is the true fingertip's, not the believed one's."""
    differ = 0
    for s in states:
        block = (s.info["block_pos"], s.info["block_yaw"])
        true = float(block_distance(env.config, env.fingertip(s), *block, jnp))
        believed = float(block_distance(env.config, s.pipeline_state.site_xpos[env.ids.fingertip], *block, jnp))
        assert float(s.metrics["distance"]) == pytest.approx(true, abs=1e-7)
        differ += abs(true - believed) > 1e-4
    assert differ > 0


def test_variable_encoder_error_is_drawn_each_step_within_its_range(env, env_reset_perturbed, env_step):
    """EV: each step's readings carry a fresh U[m, 2m] per joint."""
    _, ev = _pair(env_reset_perturbed, "EV")
    errors = np.array([np.asarray(s.info["encoder_error"]) for s in _roll(env_step, ev, np.zeros((20, 4), np.float32))])
    assert np.all((errors >= M - 1e-7) & (errors <= 2 * M + 1e-7))
    assert errors.std(axis=0).min() > 0.1 * M and abs(errors.mean() - 1.5 * M) < 0.2 * M


@pytest.mark.parametrize("kind", ["DI", "DO"])
def test_latency_delays_by_exactly_k_steps(env, env_reset_perturbed, env_step, kind):
    """DI: the observation of step t is the clean robot's of step t - k (the reset observation
    before that). DO: the command of step t moves the target at step t + k."""
    k = 3
    clean, late = _pair(env_reset_perturbed, kind, magnitude=k)
    actions = np.random.default_rng(0).uniform(-1, 1, (12, env.action_size)).astype(np.float32)
    a, b = _roll(env_step, clean, actions), _roll(env_step, late, actions)
    if kind == "DI":
        seen_clean = [np.asarray(clean.obs)] + [np.asarray(s.obs) for s in a]  # index t: after t steps
        for t, s in enumerate(b, start=1):
            np.testing.assert_array_equal(np.asarray(s.obs), seen_clean[max(t - k, 0)])
        np.testing.assert_array_equal(np.asarray(b[-1].pipeline_state.qpos), np.asarray(a[-1].pipeline_state.qpos))
    else:
        targets_clean = [np.asarray(clean.info["target"])] + [np.asarray(s.info["target"]) for s in a]
        for t, s in enumerate(b, start=1):
            np.testing.assert_array_equal(np.asarray(s.info["target"]), targets_clean[max(t - k, 0)])


@pytest.mark.parametrize(("kind", "factor"), [("GF", 1.1), ("GW", 0.9)])
def test_gain_scales_the_joint_motion(env, env_reset_perturbed, env_step, kind, factor):
    """GF/GW: each joint moves (1 +- m) x as far as a clean one from the same state, below the speed cap."""
    clean, gained = _pair(env_reset_perturbed, kind)
    action = jnp.asarray([0.3, -0.2, 0.2, 0.1])
    q0 = np.asarray(clean.pipeline_state.qpos)
    dq_clean = np.asarray(env_step(clean, action).pipeline_state.qpos) - q0
    dq = np.asarray(env_step(gained, action).pipeline_state.qpos) - q0
    cap = np.asarray(env.config.max_joint_speed) * env.mj_model.opt.timestep
    free = np.abs(dq) < 0.99 * cap
    assert free.sum() >= 4 and np.abs(dq_clean).max() > 1e-6
    np.testing.assert_allclose(dq[free], factor * dq_clean[free], rtol=1e-4, atol=1e-9)


def test_variable_gain_scales_each_joint_within_its_range(env, env_reset_perturbed, env_step):
    clean, gained = _pair(env_reset_perturbed, "GV")
    action = jnp.asarray([0.3, -0.2, 0.2, 0.1])
    q0 = np.asarray(clean.pipeline_state.qpos)
    dq_clean = np.asarray(env_step(clean, action).pipeline_state.qpos) - q0
    dq = np.asarray(env_step(gained, action).pipeline_state.qpos) - q0
    free = np.abs(dq) < 0.99 * np.asarray(env.config.max_joint_speed) * env.mj_model.opt.timestep
    ratio = dq[free] / dq_clean[free]
    m = pert.KIND_TABLE[pert.KINDS.index("GV")].default
    assert free.sum() >= 4 and np.all((ratio > 1 + m - 1e-4) & (ratio < 1 + 2 * m + 1e-4)), ratio
    assert ratio.std() > 1e-3  # each joint its own draw


def test_base_offset_shifts_the_true_fingertip_from_the_believed_one(env, env_reset_perturbed, env_step):
    """BF: the true base sits +m in x and y from where the robot's kinematics put it: it sees and
    moves as a clean robot, and its true fingertip (reward, success) is off by exactly that."""
    clean, bf = _pair(env_reset_perturbed, "BF")
    actions = np.random.default_rng(1).uniform(-1, 1, (10, env.action_size)).astype(np.float32)
    for a, b in zip(_roll(env_step, clean, actions), _roll(env_step, bf, actions)):
        np.testing.assert_array_equal(np.asarray(b.obs), np.asarray(a.obs))
        np.testing.assert_allclose(np.asarray(env.fingertip(b)) - np.asarray(env.fingertip(a)), [M, M, 0], atol=1e-7)
    # Reaching for a block beside the fingertip, so that the shift changes the distance.
    block = (jnp.asarray([0.6, 0.15, -0.15]), jnp.asarray(np.pi / 2))
    rng = jax.random.PRNGKey(0)
    moved = env_reset_perturbed(rng, jax.tree.map(lambda x: x[0], _robot("BF")), *block)
    _reward_reads_the_true_fingertip(env, _roll(env_step, moved, actions))


def test_positional_checkpoint_from_before_the_kinds_resumes(tiny_run, tiny_config, tmp_path):
    """A checkpoint of the first, positional format written before issue 13's leaves existed maps
    leaf for leaf once they are left out, and resumes with them at zero (a paper-kind robot's)."""
    import shutil

    import orbax.checkpoint as ocp

    from kuka_mjx.runs import checkpoint
    from kuka_mjx.runs.config import make_algo

    run_dir, _ = tiny_run
    algo = make_algo(tiny_config)
    abstract = jax.eval_shape(algo.init, jax.random.PRNGKey(0), tiny_config.make_scenario().stacked(OBS_SIZE))
    ts = checkpoint.restore_newest(run_dir, checkpoint.manager(run_dir), abstract)
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    shutil.rmtree(old / "checkpoints")
    shutil.rmtree(old / "checkpoint_digests")
    paths = jax.tree_util.tree_flatten_with_path(ts)[0]
    before = [x for p, x in paths if checkpoint.leaf_name(p) not in checkpoint.ISSUE13_ENV_LEAVES]
    assert len(before) == len(paths) - len(checkpoint.ISSUE13_ENV_LEAVES)  # every listed leaf exists today
    mgr = checkpoint.manager(old)
    positions = {str(i): x for i, x in enumerate(before) if x.size > 0}
    mgr.save(int(ts.updates), args=ocp.args.StandardSave(positions), force=True)
    checkpoint.write_digest(old, int(ts.updates), mgr)
    resumed = checkpoint.restore_newest(old, checkpoint.manager(old), abstract)
    for (path, want), got in zip(paths, jax.tree.leaves(resumed), strict=True):
        name = checkpoint.leaf_name(path)
        if name in checkpoint.ISSUE13_ENV_LEAVES:
            assert not np.asarray(got).any(), name
        else:
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want), err_msg=name)
