"""PPO learns: a short budget on an easy configuration beats the untrained policy by a clear margin.

Easy: 8 robots, the real arm's rated joint speeds and 100-step episodes, so that lowering
the fingertip towards the block pays within an episode. Measured with a constant rate: the
deterministic evaluation score goes from -483 (untrained) to -309 after 240 updates (192k
steps), while the same run with the advantages' sign flipped ends at -504. The margin asked
for, 100, sits between the two. The default anneals over its 4M-step budget, so over these
192k steps the rate falls only 5 %; both tests pass with it too.
"""

from __future__ import annotations

import jax
import pytest

from kuka_mjx.agents.ppo import losses
from kuka_mjx.envs.reach import JOINT_SPEEDS, OBS_SIZE
from kuka_mjx.runs.config import TrainConfig, make_algo

EASY = TrainConfig.of(
    scenario="base",
    robots=8,
    max_episode_steps=100,
    unroll_length=100,
    max_joint_speed=JOINT_SPEEDS["rated"],
    eval_episodes=2,
)
UPDATES = 240
pytestmark = pytest.mark.slow  # 240 updates each: a learning signal, not a unit
MARGIN = 100.0


def _scores(flip_advantages: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[float, float]:
    """Evaluation score of the untrained policy and after UPDATES updates."""
    if flip_advantages:
        computed = losses.with_advantages

        def flipped(*args, **kwargs):
            data = computed(*args, **kwargs)
            return data._replace(extras={**data.extras, "advantage": -data.extras["advantage"]})

        monkeypatch.setattr(losses, "with_advantages", flipped)
    algo = make_algo(EASY)
    ts = jax.jit(algo.init)(jax.random.PRNGKey(0), EASY.make_scenario().stacked(OBS_SIZE))
    evaluate = jax.jit(algo.evaluate)
    before = float(evaluate(ts, jax.random.PRNGKey(1))["all_score"])
    ts, _ = jax.jit(algo.train_updates)(ts, UPDATES)
    return before, float(evaluate(ts, jax.random.PRNGKey(1))["all_score"])


def test_ppo_improves_the_score_on_an_easy_budget(monkeypatch):
    before, after = _scores(False, monkeypatch)
    assert after > before + MARGIN, f"score {before:.0f} -> {after:.0f} after {UPDATES} updates"


def test_flipped_advantages_do_not_improve_it(monkeypatch):
    """The check above can fail: with the advantage's sign flipped, the same budget does not learn."""
    before, after = _scores(True, monkeypatch)
    assert after < before + MARGIN, f"score {before:.0f} -> {after:.0f} with flipped advantages"
