"""The "history" observation (issue 12) end to end: train, export, deploy in C MuJoCo.

Its formula and MJX/C-MuJoCo parity: tests/envs/test_parity.py.
"""

from __future__ import annotations

import json

import pytest

from kuka_mjx import runs as run_io
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.deploy import rollout
from kuka_mjx.runs.config import TrainConfig
from tests.conftest import TINY

pytestmark = pytest.mark.slow  # a program of its own (a 16-observation network): ~70 s to compile cold


@pytest.fixture(scope="module")
def history_run(tmp_path_factory):
    run_io.enable_compilation_cache()
    out = tmp_path_factory.mktemp("history") / "run"
    config = TrainConfig.of(**{**TINY, "scenario": "OF2", "observation": "history"})
    final = run_io.train_runs([config], [out], log=lambda _: None)[0]
    return out, final


def test_a_history_policy_trains_exports_and_rolls_out_in_c_mujoco(history_run, capsys):
    out, final = history_run
    assert final["all_score"] == final["all_score"]  # evaluated (not nan)
    assert json.loads((out / "config.json").read_text())["config"]["env"]["observation"] == "history"
    policy = policy_io.load(out / "policy")
    assert policy.observation_size == 16 and policy.meta["env"]["observation"] == "history"
    assert rollout.main([str(out), "--episodes", "1", "--max-steps", "12", "--robot", "3"]) == 0
    assert "robot 3 (OF 0.005)" in capsys.readouterr().out


def test_a_policy_whose_observation_size_disagrees_is_refused(history_run):
    out, _ = history_run
    policy = policy_io.load(out / "policy")
    policy.meta["env"]["observation"] = "paper"  # as if policy.json lied about its task
    with pytest.raises(rollout.RolloutError, match="policy takes 16 observations but the reach task"):
        rollout.task_config(policy, {})
