"""Shared, session-scoped fixtures: every jitted function compiles once per test run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from kuka_mjx.deploy.render import default_gl_backend

# MuJoCo binds its GL backend when first imported (below, through kuka_mjx.envs.reach):
# rendering tests need MUJOCO_GL (OSMesa on CPU, as tests/run.sh sets) chosen before that.
default_gl_backend()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

from kuka_mjx.envs.reach import ReachEnv  # noqa: E402
from kuka_mjx.envs.wrappers import perturbations_of, training_env  # noqa: E402


@pytest.fixture(scope="session")
def env() -> ReachEnv:
    return ReachEnv()


@pytest.fixture(scope="session")
def dynamic_env() -> ReachEnv:
    """The MuJoCo-servo arm at the LBR iiwa's rated joint speeds (round one's default arm)."""
    from kuka_mjx.envs.reach import JOINT_SPEEDS, ReachConfig

    env = ReachEnv(ReachConfig(arm="dynamic", max_joint_speed=JOINT_SPEEDS["rated"]))
    env.jit_reset, env.jit_step = jax.jit(env.reset), jax.jit(env.step)
    return env


@pytest.fixture(scope="session")
def env_reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="session")
def env_reset_perturbed(env):
    return jax.jit(env.reset_perturbed)


@pytest.fixture(scope="session")
def env_step(env):
    return jax.jit(env.step)


@pytest.fixture(scope="session")
def batch_reset(env):
    """jit of (rng, perturbations) -> the training env's reset state."""
    return jax.jit(lambda rng, perts: training_env(env, perts).reset(rng))


@pytest.fixture(scope="session")
def batch_step(env):
    """jit of the training env's (auto-resetting) step."""
    return jax.jit(lambda state, actions: training_env(env, perturbations_of(state)).step(state, actions))


# -- an exported policy, for rollout / export / gym tests (added for issue 6) ------------------


@dataclasses.dataclass
class ExportedRun:
    """A run directory holding config.json and policy/ of random (untrained) networks."""

    path: Path
    algo: Any  # kuka_mjx.agents.ppo.train.PPO
    params: Any  # Brax policy params
    normalizer: Any  # running_statistics state, fed fake observations


@pytest.fixture(scope="session")
def exported_run(tmp_path_factory) -> ExportedRun:
    """No training: random policy params and a normaliser with non-trivial mean and std,
    exported exactly as runs.train_runs exports a finished run."""
    from brax.training.acme import running_statistics, specs

    from kuka_mjx import runs as run_io
    from kuka_mjx.deploy import policy as policy_io
    from kuka_mjx.runs import loop
    from kuka_mjx.runs.config import TrainConfig, make_algo

    # A full-scale output layer (not training's near-zero init), so that some of these
    # random policies' means exceed [-1, 1] and the export is checked on clipped actions too.
    config = TrainConfig.of(scenario="OF1", robots=2, total_steps=1000, init_mean_scale=1.0)
    algo = make_algo(config)
    params = algo.networks.policy_network.init(jax.random.PRNGKey(0))
    size = algo.env.observation_size
    normalizer = running_statistics.init_state(specs.Array((size,), jnp.dtype("float32")))
    k_scale, k_obs = jax.random.split(jax.random.PRNGKey(1))
    scale = jax.random.uniform(k_scale, (size,), minval=0.01, maxval=0.5)
    fake = 0.3 + scale * jax.random.normal(k_obs, (256, size))
    normalizer = running_statistics.update(normalizer, fake)
    path = tmp_path_factory.mktemp("run")
    (path / "config.json").write_text(json.dumps(run_io.config_to_json(config), indent=2) + "\n")
    meta = loop.policy_meta(algo, config, env_steps=0)
    policy_io.export(path / "policy", params, normalizer, meta)
    return ExportedRun(path, algo, params, normalizer)


# The default configuration at a tiny scale: 4 robots, each update one 1200-step unroll per
# robot (4,800 env steps), three updates, an evaluation of 150-step episodes after each.
# tests/data/tiny_metrics.csv pins its numbers (tests/project/test_regression.py).
TINY = {
    "scenario": "IF2",
    "robots": 4,
    "total_steps": 14_400,  # 3 updates of 4 robots x 1200 steps
    "eval_every": 4_800,  # an evaluation after every update
    "eval_episodes": 1,
    "max_episode_steps": 150,
}
TINY_STEPS = [4_800, 9_600, 14_400]  # env_steps of its metrics.csv rows
TINY_ARGS = [
    "--scenario", "IF2", "--robots", "4", "--steps", "14400", "--eval-every", "4800",
    "--eval-episodes", "1", "--max-episode-steps", "150",
]  # fmt: skip


@pytest.fixture(scope="session")
def tiny_config():
    from kuka_mjx.runs.config import TrainConfig

    return TrainConfig.of(**TINY)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, tiny_config):
    """One short real training run (the whole pipeline), shared by the tests that read it."""
    from kuka_mjx import runs as run_io

    run_io.enable_compilation_cache()
    out = tmp_path_factory.mktemp("runs") / "tiny"
    final = run_io.train_runs([tiny_config], [out], log=lambda _: None)[0]
    return out, final
