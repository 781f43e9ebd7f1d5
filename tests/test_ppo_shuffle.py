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


def test_bench_keeps_the_per_leaf_shuffle_and_it_cuts_the_same_minibatches() -> None:
    from kuka_mjx.runs.config import TrainConfig, make_algo
    from kuka_mjx.tools.bench import PerLeafShufflePPO

    cfg = TrainConfig()
    now = make_algo(cfg)
    before = PerLeafShufflePPO(cfg.ppo, now.env, cfg.eval_episodes, cfg.total_steps)
    n = 4 * cfg.ppo.num_minibatches * 10
    data = {"reward": jnp.arange(n, dtype=jnp.float32), "obs": jnp.arange(3 * n, dtype=jnp.float32).reshape(n, 3)}
    key = jax.random.PRNGKey(7)
    a, b = now._minibatches(key, data), before._minibatches(key, data)
    assert a["obs"].shape == (cfg.ppo.num_minibatches, n // cfg.ppo.num_minibatches, 3)
    jax.tree.map(np.testing.assert_array_equal, a, b)
