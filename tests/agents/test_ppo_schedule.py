"""The annealed learning rate: full steps at the start of the budget, none once it is spent."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from kuka_mjx.envs.reach import OBS_SIZE
from kuka_mjx.runs.config import TrainConfig, make_algo

pytestmark = pytest.mark.slow  # a program of its own (a 10-step unroll): ~25 s to compile cold

# One update is 2 robots x 10 steps = 20 env steps = the whole budget.
ANNEALED = TrainConfig.of(
    scenario="base", robots=2, max_episode_steps=20, unroll_length=10, num_minibatches=2, update_epochs=1,
    total_steps=20, anneal_learning_rate=True, eval_episodes=1,
)  # fmt: skip


def _leaves(ts) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(ts.params)]


def test_annealed_rate_moves_the_weights_first_and_not_after_the_budget():
    algo = make_algo(ANNEALED)
    ts0 = jax.jit(algo.init)(jax.random.PRNGKey(0), ANNEALED.make_scenario().stacked(OBS_SIZE))
    update = jax.jit(algo.train_updates)
    ts1, m1 = update(ts0, 1)
    ts2, m2 = update(ts1, 1)
    assert int(ts1.env_steps) == ANNEALED.total_steps
    assert any(not np.array_equal(a, b) for a, b in zip(_leaves(ts0), _leaves(ts1), strict=True))
    assert float(m1["learning_rate"]) > 0
    # The second update starts with the budget spent: scale 0, the weights stay where they were.
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(ts1), _leaves(ts2), strict=True))
    assert float(m2["learning_rate"]) == 0.0
