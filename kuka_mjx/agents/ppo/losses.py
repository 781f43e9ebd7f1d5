"""PPO's loss on advantages computed once per update (the default).

Brax's `compute_ppo_loss` recomputes GAE inside every minibatch with the value net of that
moment, so minibatches must be whole sequences. Here, as in the original study's PPO
(Hafner's BatchPPO) and in CleanRL, advantages and value targets are computed once, from
the networks that collected the data, and SGD then runs on shuffled single transitions.
With the default gae_lambda = 1 and one 1200-step unroll per robot, an advantage is the
discounted return of the rest of the episode minus the value: an action's credit reaches
past the slow arm's lag and the unobserved target, which a 20-step GAE(0.95) horizon does not.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks

from kuka_mjx.agents.ppo.config import PPOConfig


def with_advantages(
    networks: ppo_networks.PPONetworks, config: PPOConfig, params: Any, normalizer: Any, data: Any
) -> Any:
    """Sequences of shape (B, T, ...) with `advantage` and `value_target` added to their extras."""
    value = networks.value_network.apply
    values = value(normalizer, params.value, data.observation)  # (B, T)
    bootstrap = value(normalizer, params.value, data.next_observation[:, -1])  # (B,)
    truncation = data.extras["state_extras"]["truncation"]
    termination = (1 - data.discount) * (1 - truncation)
    value_target, advantage = ppo_losses.compute_gae(  # Brax's GAE works time-major: (T, B)
        truncation=truncation.T,
        termination=termination.T,
        rewards=data.reward.T * config.reward_scaling,
        values=values.T,
        bootstrap_value=bootstrap,
        lambda_=config.gae_lambda,
        discount=config.discounting,
    )
    advantage = advantage.T
    if config.advantage_normalization == "robot":
        # Each row is one robot's unroll: a robot whose errors keep its returns below what the
        # shared value net expects no longer pushes every robot away from what it did.
        mean = advantage.mean(axis=1, keepdims=True)
        advantage = (advantage - mean) / (advantage.std(axis=1, keepdims=True) + 1e-8)
    return data._replace(extras={**data.extras, "advantage": advantage, "value_target": value_target.T})


def group_weights(perturbed: jax.Array, mode: str) -> jax.Array:
    """Per-robot loss weights, mean 1: all ones, or ("balanced") each non-empty group summing to
    the same total, so a minority of perturbed robots weighs as much as the clean majority."""
    if mode == "none":
        return jnp.ones(perturbed.shape, jnp.float32)
    robots = perturbed.shape[0]
    n_perturbed = perturbed.sum()
    groups = (n_perturbed > 0).astype(jnp.float32) + (n_perturbed < robots)
    size = jnp.where(perturbed, n_perturbed, robots - n_perturbed)
    return (robots / (groups * size)).astype(jnp.float32)


def _weighted_mean(weight: jax.Array) -> Callable[[jax.Array], jax.Array]:
    return lambda x: jnp.sum(x * weight) / jnp.sum(weight)


def ppo_loss(
    params: Any, normalizer: Any, data: Any, rng: jax.Array, networks: ppo_networks.PPONetworks, config: PPOConfig
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Clipped-surrogate PPO loss on transitions carrying precomputed advantages."""
    dist = networks.parametric_action_distribution
    logits = networks.policy_network.apply(normalizer, params.policy, data.observation)
    value = networks.value_network.apply(normalizer, params.value, data.observation)
    advantage = data.extras["advantage"]
    # "balanced": each transition counts as often as a resampled batch would hold it; "none"
    # takes plain means, the very program from before weights existed.
    balanced = config.group_weighting == "balanced"
    mean_of = _weighted_mean(data.extras["weight"]) if balanced else jnp.mean
    if config.advantage_normalization == "batch":  # "robot": normalised per robot already
        mean = mean_of(advantage)
        std = jnp.sqrt(mean_of((advantage - mean) ** 2)) if balanced else advantage.std()
        advantage = (advantage - mean) / (std + 1e-8)
    log_prob = dist.log_prob(logits, data.extras["policy_extras"]["raw_action"])
    ratio = jnp.exp(log_prob - data.extras["policy_extras"]["log_prob"])
    clipped = jnp.clip(ratio, 1 - config.clipping_epsilon, 1 + config.clipping_epsilon)
    # A step cut by the time limit has no return to learn from (Brax's GAE zeroes it): left out.
    valid = 1.0 - data.extras["state_extras"]["truncation"]
    policy_loss = -mean_of(jnp.minimum(ratio * advantage, clipped * advantage) * valid)
    v_loss = 0.5 * mean_of((data.extras["value_target"] - value) ** 2 * valid)
    entropy_loss = -config.entropy_cost * jnp.mean(dist.entropy(logits, rng))
    total = policy_loss + v_loss + entropy_loss
    new = dist.create_dist(logits)
    old = dist.create_dist(data.extras["policy_extras"]["distribution_params"])
    return total, {
        "total_loss": total,
        "policy_loss": policy_loss,
        "v_loss": v_loss,
        "entropy_loss": entropy_loss,
        "kl_mean": jnp.mean(new.kl_divergence(old)),
        "policy_dist_mean_std": jnp.mean(new.scale),
    }
