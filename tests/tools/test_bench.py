"""The benchmark's pipeline end to end at tiny sizes: JSON and Markdown with the expected keys.

No speed assertions (speed is what `python -m kuka_mjx.bench` reports). The plan keeps to
what compiles quickly: one env size, a few cheap profile parts, and no PPO section (its
compile alone takes ~30-50 s on two cores; training itself is covered by test_train).
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from kuka_mjx.tools import bench

pytestmark = pytest.mark.slow  # the benchmark's own programs (env, profile parts): ~90 s to compile cold

TINY = dataclasses.replace(
    bench.Plan.quick(),
    env_robots=(1,),
    env_steps=2,
    env_seconds=0.05,
    cmujoco_seconds=0.1,
    pybullet_seconds=0.2,
    profile_robots=2,
    profile_steps=2,
    profile_seconds=0.05,
    profile_only=("physics.fwd_actuation", "physics.euler", "ik", "kinematics_batched_model"),
    ppo=False,
)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    r = bench.run(TINY, log=lambda _: None)
    json_path, md_path = bench.write(r, out)
    return r, json.loads(json_path.read_text()), md_path.read_text()


def test_json_has_every_section(result):
    r, loaded, _ = result
    assert loaded == json.loads(json.dumps(r))  # JSON-able as is
    for key in ("date", "machine", "versions", "plan", "cmujoco", "pybullet", "mjx_env", "ppo", "profile", "ratios"):
        assert key in loaded
    assert loaded["machine"]["cores"] >= 1
    assert loaded["ppo"] == bench.SKIPPED_PPO


def test_cmujoco_rates_are_measured_on_this_machine(result):
    loaded = result[1]
    cmj = loaded["cmujoco"]
    assert cmj["single_thread_steps_per_s"] > 0 and cmj["multiprocess_steps_per_s"] > 0
    assert cmj["cores"] == loaded["machine"]["cores"]  # the limit scales the core count this machine has
    # The kinematic arm's work in C (the same-work reference) and the C-MuJoCo twin env.
    assert cmj["kinematic_single_thread_steps_per_s"] > 0 and cmj["twin_single_thread_steps_per_s"] > 0
    assert cmj["kinematic_limit_steps_per_s"] == pytest.approx(
        cmj["kinematic_single_thread_steps_per_s"] * cmj["cores"]
    )
    assert "C MuJoCo kinematic limit" in result[2] and "C-MuJoCo twin env" in result[2]


def test_pybullet_measured_when_installed_else_skipped(result):
    """Which branch is expected comes from the environment, not from the result itself."""
    import importlib.util

    installed = all(importlib.util.find_spec(m) is not None for m in ("gym", "pybullet", "pybullet_data"))
    pyb = result[1]["pybullet"]
    if installed:
        assert isinstance(pyb, dict), f"pybullet is installed but the benchmark skipped it: {pyb!r}"
        assert pyb["steps"] > 0 and pyb["env_steps_per_s"] > 0 and pyb["step_only_steps_per_s"] > 0
        assert "PyBullet KukaGymEnv, 1 process" in result[2]
    else:
        assert pyb == bench.SKIPPED_PYBULLET
        assert bench.SKIPPED_PYBULLET in result[2]  # and the Markdown says so


def test_env_rows_and_ratios(result):
    loaded = result[1]
    (row,) = loaded["mjx_env"]
    assert row["robots"] == 1 and row["scenario"] == "base"
    assert row["env_steps_per_s"] > 0 and row["compile_s"] > 0 and row["nonfinite_resets"] == 0
    assert row["fraction_of_cmujoco_limit"] > 0
    ratios = loaded["ratios"]
    assert ratios["robots"] == 1  # no 1024-robot row in this plan: the largest size stands in
    assert ratios["vs_cmujoco_limit"] == pytest.approx(row["fraction_of_cmujoco_limit"])
    kinematic_limit = loaded["cmujoco"]["kinematic_limit_steps_per_s"]
    assert ratios["vs_cmujoco_kinematic_limit"] == pytest.approx(row["env_steps_per_s"] / kinematic_limit)


def test_profile_parts(result):
    prof = result[1]["profile"]
    assert set(prof["parts"]) == set(TINY.profile_only)
    for part in prof["parts"].values():
        assert part["label"] and part["compile_s"] > 0  # each part was compiled and timed on its own
        assert part["share_of_batch_step"] is None  # batch_step not in this plan


def test_markdown_tables(result):
    md = result[2]
    assert "| MJX reach env, 1 robot (base) |" in md
    assert "C MuJoCo limit" in md and "Ratios at 1 robot:" in md
    assert "IK + rate limit" in md


def test_scenario_for_sizes():
    assert bench.scenario_for(1).name == "base"
    assert bench.scenario_for(1024).name == "IV25"
    assert bench.scenario_for(1024).num_robots == 1024
