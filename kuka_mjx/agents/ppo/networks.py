"""The policy and value networks: Brax's PPO MLPs, set up as the study uses them."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from flax import linen

_ACTIVATIONS = {"tanh": linen.tanh, "relu": linen.relu, "swish": linen.swish}  # config.ACTIVATIONS


def make_networks(
    observation_size: int,
    action_size: int,
    policy_hidden: tuple[int, ...],
    value_hidden: tuple[int, ...],
    activation: str,
    init_log_std: float,
    init_mean_scale: float,
) -> ppo_networks.PPONetworks:
    """Policy and value MLPs over normalised observations, with a state-independent std."""
    return ppo_networks.make_ppo_networks(
        observation_size,
        action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=policy_hidden,
        value_hidden_layer_sizes=value_hidden,
        activation=_ACTIVATIONS[activation],
        distribution_type="normal",  # state-independent std, as the original's BatchPPO
        noise_std_type="log",
        init_noise_std=float(jnp.exp(init_log_std)),
        mean_kernel_init_fn=jax.nn.initializers.orthogonal,
        mean_kernel_init_kwargs={"scale": init_mean_scale},
    )
