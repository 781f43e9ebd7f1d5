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

import dataclasses
import functools
from typing import Any

import flax
import jax
import jax.numpy as jnp
import optax
from brax.training import acting, gradients
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import optimizer as ppo_optimizer
from flax import linen

from kuka_mjx import perturbations as pert
from kuka_mjx.batch import RobotBatch, is_perturbed
from kuka_mjx.reach import IIWA14_MAX_JOINT_SPEED, ReachConfig, ReachEnv

ACTIVATIONS = {"tanh": linen.tanh, "relu": linen.relu, "swish": linen.swish}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. Defaults: the paper's released configuration where Brax allows,
    except the network width (the `paper` preset restores it; README, "Learning")."""

    scenario: str = "IV25"
    robots: int = 30
    magnitude: float | None = None
    seed: int = 0
    total_steps: int = 4_000_000
    action_mode: str = "full"
    max_episode_steps: int = 1200
    max_joint_speed: tuple[float, ...] = IIWA14_MAX_JOINT_SPEED
    # PPO (the paper: TF-Agents KL-penalty PPO; here Brax's clipped PPO, see README)
    learning_rate: float = 1e-4
    adaptive_kl: bool = True  # Brax's ADAPTIVE_KL schedule, nearest to the paper's KL target
    desired_kl: float = 0.01
    max_learning_rate: float = 1e-2  # ceiling of the adaptive schedule (Brax's default)
    discounting: float = 0.995
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    entropy_cost: float = 0.0
    reward_scaling: float = 0.01  # rewards of +-1000 would swamp a (40, 20) value net
    max_grad_norm: float = 1.0
    unroll_length: int = 20
    unrolls_per_update: int = 8  # sequences per robot per update
    num_minibatches: int = 4
    update_epochs: int = 4
    # Wider than the paper's (40, 20) (`--preset paper`): on `base`, six seeds of those ended
    # at 0.77 mean success, one never learning; (64, 64) at 0.95 (README, "Learning").
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = -1.0
    # Scale of the policy's output layer at init: near zero, so the first policy does not
    # push every robot's (unobserved, accumulating) target off to one workspace corner.
    init_mean_scale: float = 0.01
    # evaluation and bookkeeping
    eval_every: int = 400_000  # env steps
    eval_episodes: int = 2  # deterministic episodes per robot per evaluation
    checkpoint_every: int = 1  # evaluations

    @property
    def steps_per_update(self) -> int:
        return self.robots * self.unroll_length * self.unrolls_per_update

    @property
    def num_updates(self) -> int:
        return max(1, -(-self.total_steps // self.steps_per_update))

    @property
    def updates_per_eval(self) -> int:
        return max(1, min(self.num_updates, round(self.eval_every / self.steps_per_update)))

    def reach_config(self) -> ReachConfig:
        return ReachConfig(
            action_mode=self.action_mode,  # type: ignore[arg-type]
            max_episode_steps=self.max_episode_steps,
            max_joint_speed=self.max_joint_speed,
        )

    def make_scenario(self) -> pert.Scenario:
        return pert.scenario(self.scenario, self.robots, self.magnitude)

    def static_key(self) -> tuple[Any, ...]:
        """What must agree for runs to share one compiled program (all but seed/scenario)."""
        d = dataclasses.asdict(self)
        for k in ("scenario", "magnitude", "seed"):
            d.pop(k)
        return tuple(sorted(d.items()))


PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    # Every hyperparameter the paper gives, its (40, 20) networks included.
    "paper": {"policy_hidden": (40, 20), "value_hidden": (40, 20)},
    # Tuned on `base`: the default algorithm on half the budget (README, "Learning"):
    # a faster look, not the paper's protocol.
    "fast": {"total_steps": 2_000_000},
}
DEFAULT_PRESET = "default"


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


class PPO:
    """The algorithm for one static configuration; all methods are pure and vmappable."""

    def __init__(self, config: TrainConfig):
        self.config = config
        self.env = ReachEnv(config.reach_config())
        self.batch = RobotBatch(self.env)
        self.networks = ppo_networks.make_ppo_networks(
            self.env.observation_size,
            self.env.action_size,
            preprocess_observations_fn=running_statistics.normalize,
            policy_hidden_layer_sizes=config.policy_hidden,
            value_hidden_layer_sizes=config.value_hidden,
            activation=ACTIVATIONS[config.activation],
            distribution_type="normal",  # state-independent std, as TF-Agents' PPO
            noise_std_type="log",
            init_noise_std=float(jnp.exp(config.init_log_std)),
            mean_kernel_init_fn=jax.nn.initializers.orthogonal,
            mean_kernel_init_kwargs={"scale": config.init_mean_scale},
        )
        self.make_policy = ppo_networks.make_inference_fn(self.networks)
        adam = optax.inject_hyperparams(optax.adam)(learning_rate=config.learning_rate)
        self.optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)
        loss = functools.partial(
            ppo_losses.compute_ppo_loss,
            ppo_network=self.networks,
            entropy_cost=config.entropy_cost,
            discounting=config.discounting,
            reward_scaling=config.reward_scaling,
            gae_lambda=config.gae_lambda,
            clipping_epsilon=config.clipping_epsilon,
        )
        self._loss_and_grad = gradients.loss_and_pgrad(loss, pmap_axis_name=None, has_aux=True)

    # -- state --------------------------------------------------------------------

    def init(self, rng: jax.Array, perturbations: pert.Perturbation) -> TrainState:
        """A fresh run: new networks, new episodes for every robot."""
        k_policy, k_value, k_env, rng = jax.random.split(rng, 4)
        params = ppo_losses.PPONetworkParams(
            policy=self.networks.policy_network.init(k_policy),
            value=self.networks.value_network.init(k_value),
        )
        # Brax's log-std parameter and normaliser epsilon start weakly typed; updates (and
        # checkpoint restores) make them strong, which would compile the step twice.
        params = _strong(params)
        obs_spec = specs.Array((self.env.observation_size,), jnp.dtype("float32"))
        return TrainState(
            params=params,
            opt_state=self.optimizer.init(params),
            normalizer=_strong(running_statistics.init_state(obs_spec)),
            env_state=self.batch.reset(k_env, perturbations),
            rng=rng,
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
        )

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

        def collect(carry: tuple[Any, jax.Array], _: None) -> tuple[tuple[Any, jax.Array], Any]:
            env_state, key = carry
            key, k = jax.random.split(key)
            env_state, data = acting.generate_unroll(
                self.batch, env_state, policy, k, cfg.unroll_length, extra_fields=("truncation",)
            )
            return (env_state, key), (data, env_state.metrics)

        (env_state, _), (data, env_metrics) = jax.lax.scan(
            collect, (ts.env_state, k_collect), None, length=cfg.unrolls_per_update
        )
        # (unrolls, time, robots, ...) -> (unrolls * robots, time, ...): one sequence per row.
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), data)

        def epoch(carry: Any, key: jax.Array) -> tuple[Any, dict[str, jax.Array]]:
            k_perm, k_grad = jax.random.split(key)
            shuffled = jax.tree.map(
                lambda x: jax.random.permutation(k_perm, x).reshape((cfg.num_minibatches, -1) + x.shape[1:]), data
            )
            keys = jax.random.split(k_grad, cfg.num_minibatches)
            return jax.lax.scan(self._minibatch, carry, (shuffled, keys))

        (opt_state, params, _), metrics = jax.lax.scan(
            epoch, (ts.opt_state, ts.params, ts.normalizer), jax.random.split(k_sgd, cfg.update_epochs)
        )
        # Updated after SGD so the KL of the adaptive schedule compares like with like.
        normalizer = running_statistics.update(ts.normalizer, data.observation)
        done = env_metrics["episode_done"]
        metrics = {
            **jax.tree.map(jnp.mean, metrics),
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
            env_steps=ts.env_steps + cfg.steps_per_update,
            updates=ts.updates + 1,
        )
        return ts, metrics

    def _minibatch(self, carry: Any, batch: tuple[Any, jax.Array]) -> tuple[Any, dict[str, jax.Array]]:
        opt_state, params, normalizer = carry
        data, key = batch
        (_, metrics), grads = self._loss_and_grad(params, normalizer, data, key)
        if self.config.adaptive_kl:
            opt_state, lr = ppo_optimizer.adaptive_kl_learning_rate(
                opt_state, metrics["kl_mean"], self.config.desired_kl, max_learning_rate=self.config.max_learning_rate
            )
            metrics["learning_rate"] = lr
        updates, opt_state = self.optimizer.update(grads, opt_state)
        params = optax.apply_updates(params, updates)
        keep = ("total_loss", "policy_loss", "v_loss", "kl_mean", "learning_rate", "policy_dist_mean_std")
        return (opt_state, params, normalizer), {k: metrics[k] for k in keep if k in metrics}

    # -- evaluation ---------------------------------------------------------------

    def evaluate(self, ts: TrainState, rng: jax.Array) -> dict[str, jax.Array]:
        """Deterministic episodes with fresh blocks, each robot under its own perturbation.

        Every robot runs `eval_episodes` episodes; scores, success and lengths are
        reported for all robots and for the clean and perturbed groups separately.
        """
        cfg = self.config
        perts = ts.env_state.info["perturbation"]
        copies = jax.tree.map(lambda x: jnp.concatenate([x] * cfg.eval_episodes), perts)
        perturbed = is_perturbed(copies)
        state = jax.vmap(self.env.reset)(jax.random.split(rng, perturbed.shape[0]), copies)
        policy = self.make_policy((ts.normalizer, ts.params.policy), deterministic=True)
        step = jax.vmap(self.env.step)
        zeros = jnp.zeros(perturbed.shape[0])

        def cond(c: tuple[Any, ...]) -> jax.Array:
            _, active, *_, t = c
            return (active.sum() > 0) & (t < cfg.max_episode_steps)

        def body(c: tuple[Any, ...]) -> tuple[Any, ...]:
            state, active, score, length, success, t = c
            action, _ = policy(state.obs, rng)
            state = step(state, action)
            reward = jnp.nan_to_num(state.reward, nan=0.0)
            score = score + active * reward
            length = length + active
            success = jnp.maximum(success, active * state.metrics["success"])
            active = active * (1.0 - state.done) * jnp.isfinite(state.obs).all(-1)
            return state, active, score, length, success, t + 1

        init = (state, jnp.ones_like(zeros), zeros, zeros, zeros, jnp.zeros((), jnp.int32))
        _, _, score, length, success, _ = jax.lax.while_loop(cond, body, init)
        out: dict[str, jax.Array] = {}
        for group, mask in (("all", jnp.ones_like(perturbed)), ("clean", ~perturbed), ("perturbed", perturbed)):
            m = mask.astype(jnp.float32)
            n = m.sum()

            def mean(x: jax.Array, m: jax.Array = m, n: jax.Array = n) -> jax.Array:
                return jnp.where(n > 0, (x * m).sum() / jnp.maximum(n, 1), jnp.nan)

            mu = mean(score)
            out[f"{group}_score"] = mu
            out[f"{group}_score_std"] = jnp.sqrt(mean((score - mu) ** 2))
            out[f"{group}_success"] = mean(success)
            out[f"{group}_length"] = mean(length)
        return out
