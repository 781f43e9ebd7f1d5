"""Advantage normalisation: over the batch (default) or over each robot's own unroll."""

from __future__ import annotations

import dataclasses
import types

import jax.numpy as jnp
import numpy as np
from brax.training.types import Transition

from kuka_mjx.agents.ppo import losses
from kuka_mjx.agents.ppo.config import PPOConfig


def _data(rewards: np.ndarray) -> Transition:
    robots, steps = rewards.shape
    zeros = jnp.zeros((robots, steps))
    return Transition(
        observation=jnp.zeros((robots, steps, 1)),
        action=jnp.zeros((robots, steps, 1)),
        reward=jnp.asarray(rewards, jnp.float32),
        discount=jnp.ones((robots, steps)),
        next_observation=jnp.zeros((robots, steps, 1)),
        extras={"state_extras": {"truncation": zeros}},
    )


# A value net that predicts 0 everywhere: advantages are the discounted returns themselves.
ZERO_VALUE = types.SimpleNamespace(
    value_network=types.SimpleNamespace(apply=lambda norm, params, obs: jnp.zeros(obs.shape[:-1]))
)
PARAMS = types.SimpleNamespace(value=None)


def _advantages(mode: str, rewards: np.ndarray) -> np.ndarray:
    config = dataclasses.replace(PPOConfig(), advantage_normalization=mode)
    return np.asarray(losses.with_advantages(ZERO_VALUE, config, PARAMS, None, _data(rewards)).extras["advantage"])


def test_robot_mode_gives_each_robot_zero_mean_unit_spread():
    rng = np.random.default_rng(0)
    # Robot 1 does ten times worse every step (an error the shared value net cannot see).
    rewards = np.stack([rng.normal(-1, 0.1, 50), rng.normal(-10, 0.1, 50)])
    per_robot = _advantages("robot", rewards)
    np.testing.assert_allclose(per_robot.mean(axis=1), 0, atol=1e-5)
    np.testing.assert_allclose(per_robot.std(axis=1), 1, atol=1e-4)
    # In batch mode they are left raw (the loss normalises each minibatch): robot 1's are far lower.
    raw = _advantages("batch", rewards)
    assert raw[1].mean() < 5 * raw[0].mean() < 0
