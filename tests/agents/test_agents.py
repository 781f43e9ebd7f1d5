"""The agent interface (kuka_mjx.agents) and its second learner, `independent`: one policy per
robot, trained by the same run loop, checkpoints and export as the shared PPO policy."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from kuka_mjx import agents
from kuka_mjx import runs as run_io
from kuka_mjx.deploy import policy as policy_io
from kuka_mjx.runs.config import TrainConfig, make_algo
from tests.conftest import TINY

# Two runs in one program, the same seed: all robots clean, and the last robot under OF.
SCENARIOS = ("base", "OF1")
INDEPENDENT = {**TINY, "total_steps": 9_600, "agent": "independent"}


@pytest.fixture(scope="session")
def independent_runs(tmp_path_factory):
    run_io.enable_compilation_cache()
    configs = [TrainConfig.of(**{**INDEPENDENT, "scenario": s}) for s in SCENARIOS]
    root = tmp_path_factory.mktemp("independent")
    dirs = [root / s for s in SCENARIOS]
    finals = run_io.train_runs(configs, dirs, log=lambda _: None)
    algo = make_algo(configs[0])
    states = [run_io.restore_latest(d, algo, c) for d, c in zip(dirs, configs)]
    return configs, dirs, finals, states


def test_every_agent_is_registered_and_built_from_the_config():
    assert set(agents.NAMES) == {"ppo", "independent"}
    for name in agents.NAMES:
        algo = make_algo(TrainConfig.of(**TINY, agent=name))
        assert isinstance(algo, agents.AGENTS[name])


def test_an_unknown_agent_or_a_meaningless_combination_is_refused():
    with pytest.raises(ValueError, match="agent must be one of"):
        TrainConfig.of(agent="sac").check()
    with pytest.raises(ValueError, match="group_weighting must be 'none'"):
        TrainConfig.of(agent="independent", group_weighting="balanced").check()


@pytest.mark.slow  # the independent agent's own program: ~2 min to compile cold
def test_each_robot_has_its_own_networks(independent_runs):
    _, _, _, states = independent_runs
    kernels = np.asarray(states[0].params.policy["params"]["MLP_0"]["hidden_0"]["kernel"])
    assert kernels.shape[0] == TINY["robots"]  # a leading robot axis
    for i in range(1, TINY["robots"]):  # each drawn from its own key, and trained on its own data
        assert not np.allclose(kernels[0], kernels[i])


@pytest.mark.slow
def test_a_robot_learns_from_its_own_experience_only(independent_runs):
    """Robot 0 is clean in both runs; only the last robot's error differs. Robot 0's networks,
    optimiser and normaliser after training must not feel it: nothing of robot 3 reaches them."""
    _, _, _, (clean, one_perturbed) = independent_runs
    robot = lambda ts, i: jax.tree.map(lambda x: np.asarray(x[i]), (ts.params, ts.normalizer))  # noqa: E731
    for i in range(TINY["robots"] - 1):
        jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7), robot(clean, i),
                     robot(one_perturbed, i))  # fmt: skip
    last = TINY["robots"] - 1
    moved = jax.tree.leaves(jax.tree.map(lambda a, b: not np.allclose(a, b), robot(clean, last),
                                         robot(one_perturbed, last)))  # fmt: skip
    assert any(moved)  # while the perturbed robot's own networks did learn something else


@pytest.mark.slow
def test_the_run_reports_both_groups_and_exports_one_policy_per_robot(independent_runs):
    _, dirs, finals, _ = independent_runs
    assert np.isnan(finals[0]["perturbed_success"]) and np.isfinite(finals[1]["perturbed_success"])
    for d in dirs:
        names = sorted(p.name for p in (d / "policy").iterdir())
        assert names == [f"robot-{i:02d}" for i in range(TINY["robots"])]
        policy = policy_io.load(d / "policy" / "robot-02")
        assert policy.meta["trained_on"]["agent"] == "independent"
        assert np.isfinite(policy(np.zeros(policy.observation_size, np.float32))).all()
    with pytest.raises(policy_io.PolicyError, match="one policy per robot .*robot-00"):
        policy_io.load(dirs[0])


@pytest.mark.slow
def test_the_exported_policies_act_as_each_robots_networks(independent_runs):
    _, dirs, _, states = independent_runs
    algo = make_algo(TrainConfig.of(**INDEPENDENT))
    obs = np.random.default_rng(0).normal(size=(TINY["robots"], algo.env.observation_size)).astype(np.float32)
    jitted = algo._robot_policies(states[1], deterministic=True)
    expected = np.asarray(jitted(obs, jax.random.PRNGKey(0))[0])
    for i in range(TINY["robots"]):
        exported = policy_io.load(dirs[1] / "policy" / f"robot-{i:02d}")
        np.testing.assert_allclose(exported(obs[i]), expected[i], rtol=1e-5, atol=1e-6)
