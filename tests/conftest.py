"""Shared, session-scoped fixtures: every jitted function compiles once per test run."""

from __future__ import annotations

import jax
import pytest

from kuka_mjx.batch import RobotBatch
from kuka_mjx.reach import ReachEnv


@pytest.fixture(scope="session")
def env() -> ReachEnv:
    return ReachEnv()


@pytest.fixture(scope="session")
def env_reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="session")
def env_step(env):
    return jax.jit(env.step)


@pytest.fixture(scope="session")
def batch(env) -> RobotBatch:
    return RobotBatch(env)


@pytest.fixture(scope="session")
def batch_reset(batch):
    return jax.jit(batch.reset)


@pytest.fixture(scope="session")
def batch_step(batch):
    return jax.jit(batch.step)
