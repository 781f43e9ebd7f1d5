"""PPO for a batch of robots, as pure functions of (config, rng) — vmappable over runs.

Built from Brax's own PPO pieces (`brax.training.agents.ppo.networks` and `.losses`,
its adaptive-KL learning-rate rule, `acting.generate_unroll` and the running observation
normaliser), arranged PureJaxRL-style: the whole training state is one pytree, and
`train_updates` / `evaluate` are pure functions of it. That is what lets `train.py`
checkpoint and resume a run exactly (optimiser state, step counter and rng included),
and lets `sweeps/` vmap many seeds and scenarios into one compiled program. The robots'
perturbations travel inside the state, so a scenario is data, not a recompile.
"""

from __future__ import annotations

import functools
from typing import Any

import flax
import jax
import jax.numpy as jnp
import optax
from brax.envs.base import Env
from brax.training import acting, gradients
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer

from kuka_mjx import perturbations as pert
from kuka_mjx.agents.ppo import losses
from kuka_mjx.agents.ppo.config import PPOConfig
from kuka_mjx.agents.ppo.networks import make_networks
from kuka_mjx.envs.episodes import run_episodes
from kuka_mjx.envs.wrappers import perturbations_of, training_env


@flax.struct.dataclass
class TrainState:
    """Everything a run needs to continue exactly where it stopped."""

    params: ppo_losses.PPONetworkParams
    opt_state: optax.OptState
    normalizer: running_statistics.RunningStatisticsState
    env_state: Any
    rng: jax.Array
    env_steps: jax.Array
    updates: jax.Array


def _strong(tree: Any) -> Any:
    """The same arrays without weak types."""
    return jax.tree.map(lambda x: jnp.array(x, dtype=jnp.result_type(x)), tree)


def shuffle_order(key: jax.Array, data: Any) -> jax.Array:
    """One random order of the transitions in `data`, for every leaf alike.

    `jax.random.permutation(key, leaf)` on each leaf sorts every leaf anew (two rounds of a
    36k-element sort per leaf and epoch: about half of an update's time at 30 robots). Drawing
    the order once and gathering each leaf with it moves every leaf exactly as that did, bit
    for bit: the sort's keys, not its payload, decide where each element goes.
    """
    return jax.random.permutation(key, jax.tree.leaves(data)[0].shape[0])


class PPO:
    """The algorithm for one static configuration; all methods are pure and vmappable.

    `env` is a single-robot task (kuka_mjx.envs); PPO batches and auto-resets it with
    kuka_mjx.envs.wrappers and evaluates `eval_episodes` deterministic episodes per robot.
    """

    def __init__(self, config: PPOConfig, env: Env, eval_episodes: int, total_env_steps: int = 0):
        """`total_env_steps`: the run's budget, over which `anneal_learning_rate` decays the rate."""
        if config.anneal_learning_rate and total_env_steps < 1:
            raise ValueError("anneal_learning_rate needs the run's total_env_steps")
        self.check(config)
        self.config = config
        self.total_env_steps = total_env_steps
        self.env = env
        self.eval_episodes = eval_episodes
        self.networks = make_networks(
            self.env.observation_size,
            self.env.action_size,
            config.policy_hidden,
            config.value_hidden,
            config.activation,
            config.init_log_std,
            config.init_mean_scale,
        )
        self.make_policy = ppo_networks.make_inference_fn(self.networks)
        adam = optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate)
        self.optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)
        self._loss_and_grad = self._make_loss_and_grad()

    def _make_loss_and_grad(self) -> Any:
        """Our loss on advantages computed once per update (losses.py), or Brax's, which
        recomputes GAE inside every sequence minibatch (`recompute_advantages`)."""
        config = self.config
        if not config.recompute_advantages:
            loss = functools.partial(losses.ppo_loss, networks=self.networks, config=config)
            return jax.value_and_grad(loss, has_aux=True)
        loss = functools.partial(
            ppo_losses.compute_ppo_loss,
            ppo_network=self.networks,
            entropy_cost=config.entropy_cost,
            discounting=config.discounting,
            reward_scaling=config.reward_scaling,
            gae_lambda=config.gae_lambda,
            clipping_epsilon=config.clipping_epsilon,
        )
        return gradients.loss_and_pgrad(loss, pmap_axis_name=None, has_aux=True)

    # -- state --------------------------------------------------------------------

    @staticmethod
    def check(config: PPOConfig) -> None:
        """Whether this agent can run `config` (ValueError why not): PPOConfig's own checks."""
        config.check()

    def init(self, rng: jax.Array, perturbations: pert.Perturbation) -> TrainState:
        """A fresh run: new networks, new episodes for every robot."""
        k_policy, k_value, k_env, rng = jax.random.split(rng, 4)
        params, opt_state, normalizer = self._init_learners(k_policy, k_value, perturbations)
        return TrainState(
            params=params,
            opt_state=opt_state,
            normalizer=normalizer,
            env_state=training_env(self.env, perturbations).reset(k_env),
            rng=rng,
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
        )

    def _init_learners(
        self, k_policy: jax.Array, k_value: jax.Array, perturbations: pert.Perturbation
    ) -> tuple[Any, optax.OptState, Any]:
        """The run's learner state: one, shared by every robot."""
        return self._init_learner(k_policy, k_value)

    def _init_learner(self, k_policy: jax.Array, k_value: jax.Array) -> tuple[Any, optax.OptState, Any]:
        """New networks, their optimiser state and an empty observation normaliser."""
        params = ppo_losses.PPONetworkParams(
            policy=self.networks.policy_network.init(k_policy),
            value=self.networks.value_network.init(k_value),
        )
        # Brax's log-std parameter and normaliser epsilon start weakly typed; updates (and
        # checkpoint restores) make them strong, which would compile the step twice.
        params = _strong(params)
        obs_spec = specs.Array((self.env.observation_size,), jnp.dtype("float32"))
        return params, self.optimizer.init(params), _strong(running_statistics.init_state(obs_spec))

    # -- training -----------------------------------------------------------------

    def train_updates(self, ts: TrainState, num_updates: jax.Array | int) -> tuple[TrainState, dict[str, jax.Array]]:
        """Run `num_updates` PPO updates (collect, then several epochs of minibatch SGD)."""
        # A traced trip count: a short last chunk reuses the compiled program.
        _, zero = jax.eval_shape(self._update, ts)
        init = (ts, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), zero))

        def body(
            _: jax.Array, carry: tuple[TrainState, dict[str, jax.Array]]
        ) -> tuple[TrainState, dict[str, jax.Array]]:
            t, total = carry
            t, m = self._update(t)
            return t, jax.tree.map(jnp.add, total, m)

        ts, total = jax.lax.fori_loop(0, num_updates, body, init)
        return ts, jax.tree.map(lambda x: x / jnp.maximum(num_updates, 1), total)

    def _update(self, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        cfg = self.config
        rng, k_collect, k_sgd = jax.random.split(ts.rng, 3)
        policy = self.make_policy((ts.normalizer, ts.params.policy))
        env_state, data, env_metrics = self._collect(ts.env_state, policy, k_collect)
        # (unrolls, robots, time, ...) -> (unrolls * robots, time, ...): row r is robot r % robots.
        rows = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)
        robot_weight = losses.group_weights(perturbations_of(ts.env_state).perturbed, cfg.group_weighting)
        row_weight = jnp.tile(robot_weight, cfg.unrolls_per_update)
        params, opt_state, normalizer, metrics = self._learn(
            ts.params, ts.opt_state, ts.normalizer, rows, row_weight, ts.env_steps, k_sgd
        )
        return self._advance(ts, (params, opt_state, normalizer), env_state, rng, data, metrics, env_metrics)

    def _collect(self, env_state: Any, policy: Any, key: jax.Array) -> tuple[Any, Any, dict[str, jax.Array]]:
        """`unrolls_per_update` unrolls of every robot under `policy`: the next env state, the
        transitions as (unrolls, robots, time, ...) and the env's metrics of every step."""
        cfg = self.config
        env = training_env(self.env, perturbations_of(env_state))

        def collect(carry: tuple[Any, jax.Array], _: None) -> tuple[tuple[Any, jax.Array], Any]:
            env_state, key = carry
            key, k = jax.random.split(key)
            env_state, data = acting.generate_unroll(
                env, env_state, policy, k, cfg.unroll_length, extra_fields=("truncation",)
            )
            return (env_state, key), (data, env_state.metrics)

        (env_state, _), (data, env_metrics) = jax.lax.scan(
            collect, (env_state, key), None, length=cfg.unrolls_per_update
        )
        return env_state, jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data), env_metrics

    def _learn(
        self,
        params: Any,
        opt_state: optax.OptState,
        normalizer: Any,
        data: Any,
        row_weight: jax.Array,
        env_steps: jax.Array,
        key: jax.Array,
    ) -> tuple[Any, optax.OptState, Any, dict[str, jax.Array]]:
        """Several epochs of minibatch SGD on sequences `data` (rows, time, ...), each row weighing
        `row_weight` (read only by group_weighting "balanced"); then the normaliser takes them in."""
        cfg = self.config
        if not cfg.recompute_advantages:  # advantages once, then minibatches of single transitions
            data = losses.with_advantages(self.networks, cfg, params, normalizer, data)
            if cfg.group_weighting == "balanced":
                weight = row_weight[:, None] * jnp.ones_like(data.reward)
                data = data._replace(extras={**data.extras, "weight": weight})
            data = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)

        def epoch(carry: Any, key: jax.Array) -> tuple[Any, dict[str, jax.Array]]:
            k_perm, k_grad = jax.random.split(key)
            keys = jax.random.split(k_grad, cfg.num_minibatches)
            minibatches = self._minibatches(k_perm, data)
            return jax.lax.scan(functools.partial(self._minibatch, scale=scale), carry, (minibatches, keys))

        scale = jnp.ones((), jnp.float32)
        if cfg.anneal_learning_rate:
            scale = jnp.maximum(1.0 - env_steps.astype(jnp.float32) / self.total_env_steps, 0.0)

        (opt_state, params, _), metrics = jax.lax.scan(
            epoch, (opt_state, params, normalizer), jax.random.split(key, cfg.update_epochs)
        )
        # Updated after SGD so the KL of the adaptive schedule compares like with like.
        normalizer = running_statistics.update(normalizer, data.observation)
        return params, opt_state, normalizer, jax.tree.map(jnp.mean, metrics)

    def _advance(
        self,
        ts: TrainState,
        learner: tuple[Any, optax.OptState, Any],
        env_state: Any,
        rng: jax.Array,
        data: Any,
        metrics: dict[str, jax.Array],
        env_metrics: dict[str, jax.Array],
    ) -> tuple[TrainState, dict[str, jax.Array]]:
        """The state after one update, and the update's metrics with the episodes it finished."""
        params, opt_state, normalizer = learner
        done = env_metrics["episode_done"]
        metrics = {
            **metrics,
            "train_episode_score": (env_metrics["episode_score"] * done).sum() / jnp.maximum(done.sum(), 1),
            "train_success": (env_metrics["success"] * done).sum() / jnp.maximum(done.sum(), 1),
            "nonfinite_resets": env_metrics["nonfinite"].sum(),
        }
        ts = ts.replace(
            params=params,
            opt_state=opt_state,
            normalizer=normalizer,
            env_state=env_state,
            rng=rng,
            env_steps=ts.env_steps + data.reward.size,  # every robot's steps of this update
            updates=ts.updates + 1,
        )
        return ts, metrics

    def _minibatches(self, key: jax.Array, data: Any) -> Any:
        """The transitions of `data` in a random order, cut into `num_minibatches` (a leading axis)."""
        order = shuffle_order(key, data)
        return jax.tree.map(
            lambda x: jnp.take(x, order, axis=0, unique_indices=True).reshape(
                (self.config.num_minibatches, -1) + x.shape[1:]
            ),
            data,
        )

    def _minibatch(
        self, carry: Any, batch: tuple[Any, jax.Array], scale: jax.Array
    ) -> tuple[Any, dict[str, jax.Array]]:
        opt_state, params, normalizer = carry
        data, key = batch
        (_, metrics), grads = self._loss_and_grad(params, normalizer, data, key)
        if self.config.adaptive_kl:
            opt_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
                opt_state, metrics["kl_mean"], self.config.desired_kl, max_learning_rate=self.config.max_learning_rate
            )
            metrics["learning_rate"] = lr
        else:  # a constant rate, reported all the same: metrics.csv has the column either way
            metrics["learning_rate"] = jnp.asarray(self.config.learning_rate, jnp.float32)
        updates, opt_state = self.optimizer.update(grads, opt_state)
        if self.config.anneal_learning_rate:
            # Adam's step is linear in its rate: scaling the step anneals the rate without
            # touching the adaptive schedule's own state.
            metrics["learning_rate"] = metrics["learning_rate"] * scale
            updates = jax.tree.map(lambda u: u * scale, updates)
        params = optax.apply_updates(params, updates)
        keep = (
            "total_loss",
            "policy_loss",
            "v_loss",
            "entropy_loss",
            "kl_mean",
            "learning_rate",
            "policy_dist_mean_std",
        )
        return (opt_state, params, normalizer), {k: metrics[k] for k in keep}

    # -- evaluation ---------------------------------------------------------------

    def evaluate(
        self, ts: TrainState, rng: jax.Array, perturbations: pert.Perturbation | None = None, unscored: int = 1
    ) -> dict[str, jax.Array]:
        """Deterministic episodes with fresh blocks, each robot under its own perturbation.

        Every robot runs `self.eval_episodes` episodes; scores, success and lengths are
        reported for all robots and for the clean and perturbed groups separately.
        `perturbations` (stacked per robot, as the training batch's) evaluates the policy under
        other errors than it trained with; the groups are then that stack's. `unscored`: the
        episodes an observation that remembers the last plays before each scored one (run_episodes).
        """
        if perturbations is None:
            perturbations = perturbations_of(ts.env_state)
        policy = self.make_policy((ts.normalizer, ts.params.policy), deterministic=True)

        def act(state: Any) -> jax.Array:
            return policy(state.obs, rng)[0]

        return run_episodes(self.env, perturbations, rng, self.eval_episodes, act, unscored)

    def policies(self, ts: TrainState) -> dict[str, tuple[Any, Any]]:
        """The deterministic policy to export, as (policy params, normaliser): one, shared, named ""."""
        return {"": (ts.params.policy, ts.normalizer)}
