"""The Gymnasium env: passes Gymnasium's checker and runs the task's episodes."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from kuka_mjx.deploy import gym as kuka_gym
from kuka_mjx.envs.reach import ReachConfig


@pytest.mark.parametrize("kwargs", [{"scenario": "IV25", "robot": 29}, {"scenario": "OV5", "robot": 29}])
def test_check_env_passes(kwargs):
    env = kuka_gym.KukaReachEnv(**kwargs)
    check_env(env, skip_render_check=True)
    env.close()


def test_check_env_passes_on_the_registered_env_with_rendering():
    env = gymnasium.make(kuka_gym.ENV_ID, render_mode="rgb_array", width=160, height=120)
    check_env(env.unwrapped)  # with a spec, the checker also renders each render mode
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.std() > 10
    env.close()


def test_make_steps_and_truncates():
    env = gymnasium.make(kuka_gym.ENV_ID, config=ReachConfig(max_episode_steps=5))
    obs, info = env.reset(seed=0)
    assert obs.shape == (9,) and obs.dtype == np.float32 and info["distance"] > 0
    for t in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float) and -20.0 < reward < 0.0
        assert not terminated and truncated == (t == 4)
    env.close()


def test_reaching_terminates_and_modes_set_action_space():
    env = kuka_gym.KukaReachEnv(config=ReachConfig(action_mode="xy-descend"))
    assert env.action_space.shape == (2,)
    tip = env.sim.fingertip
    # block just under the fingertip: one step reaches it
    env.reset(seed=1, options={"block_pos": tip - np.array([0.0, 0.0, 0.031]), "block_yaw": 0.0})
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert terminated and not truncated and info["success"] and reward > 990.0


@pytest.mark.parametrize("arm", ["kinematic", "dynamic"])
def test_nan_action_is_a_value_error_and_inf_is_clipped(arm, tmp_path, monkeypatch):
    """Issue 14: a NaN action used to be accepted (NaN observations on the kinematic arm; on the
    dynamic arm MuJoCo reset the state and wrote MUJOCO_LOG.TXT into the working directory)."""
    monkeypatch.chdir(tmp_path)
    env = kuka_gym.KukaReachEnv(config=ReachConfig(arm=arm))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must not be NaN"):
        env.step(np.array([np.nan, 0.0, 0.0, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"action must have shape \(4,\)"):
        env.step(np.zeros(3))
    clipped, _, _, _, _ = env.step(np.array([np.inf, -np.inf, 1e300, 0.0]))
    env.reset(seed=0)
    edge, _, _, _, _ = env.step(np.array([1.0, -1.0, 1.0, 0.0]))
    assert np.array_equal(clipped, edge)
    with pytest.raises(ValueError, match="block_pos must be finite"):
        env.reset(options={"block_pos": (np.nan, 0.0, 0.0)})
    assert list(tmp_path.iterdir()) == []
