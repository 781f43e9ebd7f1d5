"""Independent learners: every robot trains its own PPO networks on its own experience only.

The control that tells what sharing does (docs/dose): the shared policy learns from all 30
robots' transitions at once; here robot i's policy, value net, optimiser and observation
normaliser see robot i's transitions alone. The networks, the loss and every hyperparameter
are PPO's (kuka_mjx.agents.ppo), run once per robot under `jax.vmap`: the state is PPO's
TrainState with a leading robot axis on the learner's parts, so checkpoints, resume and the
evaluation loop treat it as any other agent's.

A robot's update sees `unroll_length x unrolls_per_update` transitions (1,200 by default, a
30th of the shared policy's), cut into the same number of minibatches.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from kuka_mjx import perturbations as pert
from kuka_mjx.agents.ppo.config import PPOConfig
from kuka_mjx.agents.ppo.train import PPO, TrainState
from kuka_mjx.envs.episodes import run_episodes
from kuka_mjx.envs.wrappers import perturbations_of


class IndependentPPO(PPO):
    """PPO with one learner per robot; the same interface (kuka_mjx.agents.Agent)."""

    @staticmethod
    def check(config: PPOConfig) -> None:
        """PPO's checks, and no group weighting: a robot alone is one group, with nothing to balance."""
        PPO.check(config)
        if config.group_weighting != "none":
            raise ValueError("agent 'independent' trains each robot alone: group_weighting must be 'none'")

    def _init_learners(self, k_policy: jax.Array, k_value: jax.Array, perturbations: pert.Perturbation) -> Any:
        """New networks for every robot, each from its own key."""
        robots = perturbations.perturbed.shape[0]
        return jax.vmap(self._init_learner)(jax.random.split(k_policy, robots), jax.random.split(k_value, robots))

    def _update(self, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        rng, k_collect, k_sgd = jax.random.split(ts.rng, 3)
        env_state, data, env_metrics = self._collect(ts.env_state, self._robot_policies(ts), k_collect)
        per_robot = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)  # (robots, unrolls, time, ...)
        robots = per_robot.reward.shape[0]
        ones = jnp.ones((self.config.unrolls_per_update,), jnp.float32)
        params, opt_state, normalizer, metrics = jax.vmap(self._learn, in_axes=(0, 0, 0, 0, None, None, 0))(
            ts.params, ts.opt_state, ts.normalizer, per_robot, ones, ts.env_steps, jax.random.split(k_sgd, robots)
        )
        metrics = jax.tree.map(jnp.mean, metrics)  # over robots: the columns a shared run has
        return self._advance(ts, (params, opt_state, normalizer), env_state, rng, data, metrics, env_metrics)

    def _robot_policies(self, ts: TrainState, deterministic: bool = False) -> Any:
        """A batch policy over (robots, obs): robot i acts with its own networks and noise key."""

        def one(normalizer: Any, params: Any, obs: jax.Array, key: jax.Array) -> Any:
            return self.make_policy((normalizer, params), deterministic=deterministic)(obs, key)

        def policy(obs: jax.Array, key: jax.Array) -> Any:
            keys = jax.random.split(key, obs.shape[0])
            return jax.vmap(one)(ts.normalizer, ts.params.policy, obs, keys)

        return policy

    def evaluate(
        self, ts: TrainState, rng: jax.Array, perturbations: pert.Perturbation | None = None, unscored: int = 1
    ) -> dict[str, jax.Array]:
        """PPO's evaluation, robot i acting with its own policy in each of its episodes."""
        if perturbations is None:
            perturbations = perturbations_of(ts.env_state)
        policy = self._robot_policies(ts, deterministic=True)
        robots = perturbations.perturbed.shape[0]

        def act(state: Any) -> jax.Array:  # the batch is `eval_episodes` copies of the robots, robot-minor
            obs = state.obs.reshape((-1, robots) + state.obs.shape[1:])
            actions = jax.vmap(lambda o: policy(o, rng)[0])(obs)
            return actions.reshape((-1,) + actions.shape[2:])

        return run_episodes(self.env, perturbations, rng, self.eval_episodes, act, unscored)

    def policies(self, ts: TrainState) -> dict[str, tuple[Any, Any]]:
        """One deterministic policy per robot, `robot-00`, `robot-01`, ...: (params, normalizer)."""
        robots = jax.tree.leaves(ts.normalizer)[0].shape[0]
        return {
            f"robot-{i:02d}": jax.tree.map(lambda x, i=i: x[i], (ts.params.policy, ts.normalizer))
            for i in range(robots)
        }
