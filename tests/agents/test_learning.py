"""What the learner must do beyond not crashing: a constant learning rate runs, losses are written."""

from __future__ import annotations

import csv
import math

import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.runs.metrics import LOSS_FIELDS


@pytest.mark.slow  # a program of its own (constant rate, 20-step unroll): ~65 s to compile cold
def test_constant_learning_rate_runs_and_reports_it(tmp_path):
    """adaptive_kl=False used to crash at the first evaluation (no learning_rate to write)."""
    config = run_io.TrainConfig.of(
        scenario="OF1", robots=2, total_steps=640, eval_every=320, eval_episodes=1, max_episode_steps=20,
        adaptive_kl=False, learning_rate=3e-4, unroll_length=20, unrolls_per_update=8,
        anneal_learning_rate=False,  # constant: the default anneals (tests/agents/test_ppo_schedule.py)
    )  # fmt: skip
    run_io.train_runs([config], [tmp_path / "run"], log=lambda _: None)
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["updates"]) for r in rows] == [1, 2]
    assert all(float(r["learning_rate"]) == 3e-4 for r in rows)
    for r in rows:
        assert all(math.isfinite(float(r[k])) for k in LOSS_FIELDS)
        assert float(r["v_loss"]) > 0 and float(r["policy_dist_mean_std"]) > 0
