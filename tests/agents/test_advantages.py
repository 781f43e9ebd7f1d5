"""Advantage normalisation: over the batch (default) or over each robot's own unroll."""

from __future__ import annotations

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import networks as ppo_networks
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


def test_balanced_weights_give_each_group_the_same_total():
    perturbed = jnp.array([True] + [False] * 5)  # OF1 of 6: the perturbed robot weighs 3, each clean 0.6
    np.testing.assert_allclose(losses.group_weights(perturbed, "balanced"), [3.0] + [0.6] * 5, rtol=1e-6)
    np.testing.assert_allclose(losses.group_weights(perturbed, "none"), 1.0)
    # One group only (base, or every robot perturbed): nothing to balance.
    for same in (jnp.zeros(4, bool), jnp.ones(4, bool)):
        np.testing.assert_allclose(losses.group_weights(same, "balanced"), 1.0)


def _loss(config: PPOConfig, data: Transition) -> float:
    """ppo_loss of `data` under a linear policy and value net on a one-number observation."""
    nets = ppo_networks.make_ppo_networks(1, 1, policy_hidden_layer_sizes=(), value_hidden_layer_sizes=())
    params = types.SimpleNamespace(
        policy=nets.policy_network.init(jax.random.PRNGKey(0)), value=nets.value_network.init(jax.random.PRNGKey(1))
    )
    norm = running_statistics.init_state(specs.Array((1,), jnp.dtype("float32")))
    total, _ = losses.ppo_loss(params, norm, data, jax.random.PRNGKey(2), nets, config)
    return float(total)


def test_balanced_loss_is_the_loss_of_a_batch_oversampling_the_minority():
    rng = np.random.default_rng(1)
    n = 12  # transitions: 3 from the one perturbed robot, 9 from three clean robots
    perturbed = np.array([True] * 3 + [False] * 9)
    fields = {
        "observation": rng.normal(size=(n, 1)),
        "raw_action": rng.normal(size=(n, 1)),
        "log_prob": rng.normal(-1, 0.3, n),
        "advantage": rng.normal(size=n),
        "value_target": rng.normal(size=n),
    }
    weight = np.where(perturbed, 2.0, 2 / 3)  # group_weights for 1 perturbed robot of 4

    def transitions(index: np.ndarray, weight: np.ndarray | None) -> Transition:
        f = {k: jnp.asarray(v[index], jnp.float32) for k, v in fields.items()}
        extras = {
            "state_extras": {"truncation": jnp.zeros(len(index))},
            "policy_extras": {
                "raw_action": f["raw_action"],
                "log_prob": f["log_prob"],
                "distribution_params": jnp.zeros((len(index), 2)),
            },
            "advantage": f["advantage"],
            "value_target": f["value_target"],
        }
        if weight is not None:
            extras["weight"] = jnp.asarray(weight, jnp.float32)
        zeros = jnp.zeros(len(index))
        return Transition(f["observation"], f["raw_action"], zeros, zeros + 1, f["observation"], extras)

    balanced = dataclasses.replace(PPOConfig(), group_weighting="balanced")
    weighted = _loss(balanced, transitions(np.arange(n), weight))
    # The same batch with the perturbed robot's transitions three times over: equal group totals.
    oversampled = _loss(PPOConfig(), transitions(np.concatenate([np.arange(n)] + [np.arange(3)] * 2), None))
    np.testing.assert_allclose(weighted, oversampled, rtol=1e-5)
    assert abs(weighted - _loss(PPOConfig(), transitions(np.arange(n), None))) > 1e-3  # and the weights matter
