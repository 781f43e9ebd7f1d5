"""Many robots as one program: Brax-style wrappers over a single-robot task.

`RobotBatch(env, perturbations)` stacks N robots on a leading axis; robot i always carries
perturbation i (tied to its index, never to the rng keys a trainer passes), so evaluation
knows which robots are clean. `AutoReset` restarts finished episodes with a freshly drawn
block pose inside jit (Brax's stock AutoResetWrapper would restore a cached first state; what an
episode starts afresh is the task's `episode_fields`),
resets a robot whose state turns non-finite on its own without touching the rest of the
batch, and keeps each robot's running episode score; what an observation remembers across
episodes (the task's `memory_fields`) carries into the new one. Both keep Brax's `reset(rng)` /
`step(state, action)`; the perturbations are data the wrapper holds (they may be traced
arrays, so one compiled program serves every scenario).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

from kuka_mjx import perturbations as pert


def perturbations_of(state: State) -> pert.Perturbation:
    """The per-robot perturbations a batch's state carries (stacked on the robot axis)."""
    return state.info["perturbation"]


def memory_fields(task: Env) -> tuple[str, ...]:
    """The `state.info` entries `task` carries from one episode into the next (its `memory_fields`;
    none for a task that does not declare them), which it observes through `task.with_memory`."""
    return getattr(task, "memory_fields", ())


def group_masks(perturbations: pert.Perturbation) -> dict[str, jax.Array]:
    """The reporting groups as per-robot masks, from the one `perturbed` flag the scenario set."""
    perturbed = perturbations.perturbed
    return {"all": jnp.ones_like(perturbed), "clean": ~perturbed, "perturbed": perturbed}


class RobotBatch(Wrapper):
    """N robots stepped together; robot i carries `perturbations[i]`. Needs `env.reset_perturbed`."""

    def __init__(self, env: Env, perturbations: pert.Perturbation):
        super().__init__(env)
        self.perturbations = perturbations

    @property
    def num_robots(self) -> int:
        return int(self.perturbations.perturbed.shape[0])

    def reset(self, rng: jax.Array) -> State:
        """Fresh episodes for every robot, one rng key each."""
        return self.reset_robots(jax.random.split(rng, self.num_robots), self.perturbations)

    def reset_robots(self, keys: jax.Array, perturbations: pert.Perturbation) -> State:
        """Fresh episodes for robots given their keys and perturbations (what auto-reset needs)."""
        in_use = pert.in_use(perturbations)  # one flag per kind for the whole batch
        return jax.vmap(lambda k, p: self.env.reset_perturbed(k, p, in_use=in_use))(keys, perturbations)

    def step(self, state: State, action: jax.Array) -> State:
        in_use = pert.in_use(perturbations_of(state))
        return jax.vmap(lambda s, a: self.env.step(s, a, in_use))(state, action)

    def group_masks(self) -> dict[str, jax.Array]:
        return group_masks(self.perturbations)


class AutoReset(Wrapper):
    """Full auto-reset of a RobotBatch, with a non-finite guard and per-robot episode scores."""

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        zeros = jnp.zeros(state.reward.shape[0])
        state.info.update(score=zeros, nonfinite_resets=zeros)
        state.metrics.update(episode_score=zeros, episode_done=zeros, nonfinite=zeros)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        """Step every robot; restart finished or blown-up robots with fresh episodes."""
        nxt = self.env.step(state, action)
        data = nxt.pipeline_state
        finite = (
            jnp.isfinite(data.qpos).all(-1)
            & jnp.isfinite(data.qvel).all(-1)
            & jnp.isfinite(nxt.obs).all(-1)
            & jnp.isfinite(nxt.reward)
        )
        bad = (~finite).astype(jnp.float32)
        reward = jnp.where(finite, nxt.reward, 0.0)
        # A blow-up is the simulator's fault, not the policy's: end it as a truncation.
        truncation = jnp.maximum(nxt.info["truncation"], bad)
        done = jnp.maximum(nxt.done, bad)
        score = state.info["score"] + reward

        keys = jax.vmap(jax.random.split)(nxt.info["rng"])
        fresh = self.env.reset_robots(keys[:, 1], perturbations_of(nxt))
        info = {**nxt.info, "rng": keys[:, 0], "truncation": truncation}
        restart = done > 0

        def pick(a: jax.Array, b: jax.Array) -> jax.Array:
            return jnp.where(restart.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

        # Everything an episode starts afresh, as the task declares it; the perturbation and the rng carry on.
        data = jax.tree.map(pick, fresh.pipeline_state, data)
        for k in self.env.unwrapped.episode_fields:
            info[k] = pick(fresh.info[k], info[k])
        info["score"] = jnp.where(restart, 0.0, score)
        info["nonfinite_resets"] = state.info["nonfinite_resets"] + bad
        metrics = {
            **nxt.metrics,
            "episode_score": jnp.where(restart, score, 0.0),
            "episode_done": done,
            "nonfinite": bad,
        }
        # A fresh episode observes what the last one left in the memory fields (the last reach's reading).
        task = self.env.unwrapped
        obs = pick(task.with_memory(fresh.obs, info) if memory_fields(task) else fresh.obs, nxt.obs)
        return nxt.replace(pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info)


def training_env(env: Env, perturbations: pert.Perturbation) -> AutoReset:
    """The batched, auto-resetting env a trainer steps."""
    return AutoReset(RobotBatch(env, perturbations))
