"""The arm's motion law: the kinematic arm moves as PyBullet's position-controlled Kuka."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kuka_mjx.envs.reach import ORIGINAL_MAX_JOINT_SPEED, ReachConfig, load_model, position_control
from kuka_mjx.tools import arm_probe
from tests.helpers import DATA

FIXTURE = DATA / "pybullet_position_control.json"


@pytest.fixture(scope="module")
def pybullet_responses() -> list[dict]:
    return json.loads(FIXTURE.read_text())["responses"]


def _replay(record: dict) -> tuple[np.ndarray, np.ndarray]:
    """The law's trajectory and PyBullet's for one recorded target jump."""
    cfg, model = ReachConfig(), load_model()
    q, target = np.array(record["start"]), np.array(record["target"])
    ours = []
    for _ in record["angles"]:
        q = position_control(cfg, model, q, target - q, np)
        ours.append(q)
    return np.array(ours), np.array(record["angles"])


def test_law_reproduces_pybullets_measured_response(pybullet_responses):
    """Cap, approach and final angle match PyBullet for jumps from 0.5 mrad to 0.5 rad."""
    for record in pybullet_responses:
        ours, theirs = _replay(record)
        # PyBullet's 200 N m motors cannot give joints 1-2 (which carry the whole arm) the
        # full first-step velocity: they start < 1 mrad behind, a lag that stays while the
        # cap holds and then closes like the law's.
        err = np.abs(ours - theirs)
        assert err.max() < 1e-3, record["jump"]
        assert err[:, 2:].max() < 2e-4, record["jump"]
        if record["jump"] <= 0.05:  # reached within the recorded steps
            assert err[-1].max() < 1e-5, record["jump"]


def test_law_speed_cap_and_approach_rate(pybullet_responses):
    """PyBullet's measured steady speed is the 0.35 rad/s cap; near the target 30 % of the error closes per step."""
    big = next(r for r in pybullet_responses if r["jump"] >= 0.5)
    small = next(r for r in pybullet_responses if r["jump"] == 0.005)
    steps = np.abs(np.diff(np.array(big["angles"]), axis=0))[10:]
    np.testing.assert_allclose(steps, ORIGINAL_MAX_JOINT_SPEED[0] / 240, rtol=1e-3)
    err = np.abs(np.array(small["target"]) - np.array(small["angles"]))
    # 5 %: the joints' motions disturb each other slightly through the arm's dynamics.
    np.testing.assert_allclose(err[1:11] / err[:10], 1 - ReachConfig().position_gain, rtol=0.05)


def test_every_joint_is_capped_on_its_own(env, env_reset, env_step):
    """Through the env: each joint moves 30 % of its IK error, clipped at 0.35 rad/s on its own,
    so a joint at the cap does not slow the others (a scaled-together limiter would)."""
    assert env.config.arm == "kinematic"
    state = env_reset(jax.random.PRNGKey(0))
    cap = ORIGINAL_MAX_JOINT_SPEED[0] * env.mj_model.opt.timestep
    mixed = 0
    for action in [jnp.array([0.3, 0.0, 0.0, 0.0])] * 20 + [jnp.array([0.0, 0.3, -1.0, 0.5])] * 20:
        q = np.asarray(state.pipeline_state.qpos)
        state = env_step(state, action)
        dq = np.asarray(state.pipeline_state.qpos) - q
        ik_error = np.asarray(state.pipeline_state.ctrl) - q  # the kinematic arm keeps its IK target in ctrl
        np.testing.assert_allclose(dq, np.clip(0.3 * ik_error, -cap, cap), atol=1e-7)
        at_cap = np.isclose(np.abs(dq), cap, rtol=1e-4)
        mixed += at_cap.any() and (~at_cap & (np.abs(dq) > 0.05 * cap)).any()
    assert mixed > 0, "no step had one joint at the cap and another moving below it"


def test_scripted_reach_takes_as_long_as_the_original():
    """Driving the target straight at the far-corner block reaches it in PyBullet's time (591 steps
    measured there with the same probe; README) within 15 %, not in the rated arm's ~180."""
    (steps,) = arm_probe.reach_steps(ReachConfig(), [(0.67, 0.20)]).values()
    assert steps is not None and abs(steps - 591) <= 0.15 * 591, steps
