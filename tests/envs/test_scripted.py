"""The scripted physical limit (envs/scripted.py): what success is possible at all for a robot."""

from __future__ import annotations

import json

import jax
import pytest

from kuka_mjx import perturbations as pert
from kuka_mjx import runs as run_io
from kuka_mjx.envs.episodes import run_episodes
from kuka_mjx.envs.reach import ReachEnv
from kuka_mjx.envs.scripted import limit_controller
from kuka_mjx.runs.config import TrainConfig
from kuka_mjx.study import dose_eval

pytestmark = pytest.mark.slow  # its own evaluation program: ~40 s to compile

ROBOTS = 20  # one episode each: 20 block poses


@pytest.fixture(scope="module")
def limit():
    env = ReachEnv()
    run = jax.jit(lambda perts: run_episodes(env, perts, jax.random.PRNGKey(0), 1, limit_controller(env)))
    return lambda name, m=None: jax.device_get(run(pert.scenario(name, ROBOTS, m).stacked(env.sensor_size)))


def test_the_limit_reaches_the_block_on_a_clean_robot_in_every_one_of_20_poses(limit):
    assert float(limit("base")["all_success"]) == 1.0


def test_it_cancels_a_known_command_error_and_meets_what_cannot_be_cancelled(limit):
    # OF at 5 mm: a = -1 still stops x (5 - 5 mm), so every pose is reached; OV at 5 mm adds U[5, 10] mm:
    # no action stops x any more, and the limit itself falls short.
    assert float(limit("OF20", 0.005)["all_success"]) == 1.0
    assert float(limit("OV20", 0.005)["all_success"]) < 0.8


def test_dose_records_the_limit_per_kind_and_magnitude(tmp_path):
    run = tmp_path / f"OF{ROBOTS}-m0.005-s0"
    run.mkdir()
    config = TrainConfig(scenario=f"OF{ROBOTS}", robots=ROBOTS)
    (run / "config.json").write_text(json.dumps(run_io.config_to_json(config)))
    (run / "final.json").write_text("{}")
    rows = dose_eval._evaluate_limits([run], {}, [], episodes=1, seed=0, log=lambda _: None)
    assert [r["run"] for r in rows] == ["limit-OF-m0.005"] and rows[0]["perturbed"]["success"] == 1.0
