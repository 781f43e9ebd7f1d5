"""PPO's minibatch shuffle: one drawn order gathers every leaf exactly as permuting each leaf did."""

import jax
import jax.numpy as jnp
import numpy as np

from kuka_mjx.agents.ppo.train import shuffle_order


def test_one_order_moves_every_leaf_as_its_own_permutation() -> None:
    # Sizes around the 36k transitions of an update (two sort rounds) and a small one (one round).
    for n in (36_000, 1_000):
        data = {
            "reward": jnp.arange(n, dtype=jnp.float32),  # a 1-D leaf: permutation shuffles it directly
            "observation": jnp.arange(n * 9, dtype=jnp.float32).reshape(n, 9),  # gathered by an index
        }
        for seed in range(3):
            key = jax.random.PRNGKey(seed)
            order = shuffle_order(key, data)
            assert sorted(np.asarray(order).tolist()) == list(range(n))  # a permutation
            for leaf in data.values():
                np.testing.assert_array_equal(jnp.take(leaf, order, axis=0), jax.random.permutation(key, leaf))
