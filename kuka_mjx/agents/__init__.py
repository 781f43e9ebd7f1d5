"""Learners, one package each, and the interface `kuka_mjx.runs` drives them through.

A new learner is a package here plus one row in `AGENTS`; `TrainConfig.agent` picks it
(`train.py --set agent=independent`). Every agent takes PPO's hyperparameters (PPOConfig):
one with hyperparameters of its own also needs its config part in runs/config.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import jax
from brax.envs.base import Env

from kuka_mjx import perturbations as pert
from kuka_mjx.agents.independent.train import IndependentPPO
from kuka_mjx.agents.ppo.config import PPOConfig
from kuka_mjx.agents.ppo.train import PPO


class Agent(Protocol):
    """What the run loop, checkpoints, evaluation and export need of a learner.

    Its state is a pytree with at least `params`, `normalizer` (checked finite after every
    update), `env_state` (which carries the robots' perturbations), `env_steps` and `updates`;
    every method is pure, so the loop can vmap it over runs and jit it.
    """

    env: Env
    config: PPOConfig

    @staticmethod
    def check(config: PPOConfig) -> None:
        """Whether this agent can run `config`: a ValueError saying why not (TrainConfig.check calls it)."""
        ...

    def init(self, rng: jax.Array, perturbations: pert.Perturbation) -> Any:
        """A fresh run's state."""
        ...

    def train_updates(self, state: Any, num_updates: jax.Array | int) -> tuple[Any, dict[str, jax.Array]]:
        """`num_updates` updates; the new state and the updates' mean metrics."""
        ...

    def evaluate(
        self, state: Any, rng: jax.Array, perturbations: pert.Perturbation | None = None, unscored: int = 1
    ) -> dict[str, jax.Array]:
        """Deterministic episodes per robot: `{all,clean,perturbed}_{score,score_std,success,length}`;
        `unscored`: envs.episodes.run_episodes's (an observation that remembers the last episode)."""
        ...

    def policies(self, state: Any) -> dict[str, tuple[Any, Any]]:
        """The deterministic policies to export, name -> (policy params, normaliser); "" is the run's
        one policy, other names become subdirectories of policy/."""
        ...


# name -> the agent's class: constructor(config, single-robot env, eval episodes per robot, the run's total
# env steps), and its static check(config)
AGENTS: dict[str, Callable[[PPOConfig, Env, int, int], Agent]] = {
    "ppo": PPO,  # one policy shared by every robot: the study's learner
    "independent": IndependentPPO,  # one policy per robot, nothing shared: the control
}
NAMES: tuple[str, ...] = tuple(AGENTS)
