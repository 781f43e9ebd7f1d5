"""Many robots as one program: vmapped reach envs with per-robot perturbations.

`RobotBatch` stacks N robots on a leading axis. Robot i always carries perturbation i
(tied to its index, never to the rng keys a trainer passes), so evaluation knows which
robots are clean. Finished episodes restart with a freshly drawn block pose inside jit
(Brax's stock AutoResetWrapper would restore a cached first state), and a robot whose
state turns non-finite is reset on its own without touching the rest of the batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State

from kuka_mjx import perturbations as pert
from kuka_mjx.reach import ReachEnv


def num_robots(perturbations: pert.Perturbation) -> int:
    return int(perturbations.obs_offset.shape[0])


def is_perturbed(perturbations: pert.Perturbation) -> jax.Array:
    """Per-robot flag: does this robot carry any error at all?"""
    leaves = jax.tree.leaves(perturbations)
    return jnp.stack([jnp.any(x != 0, axis=-1) for x in leaves]).any(0)


class RobotBatch:
    """N robots stepped together; `reset(rng, perturbations)` / `step(state, actions)` are pure."""

    def __init__(self, env: ReachEnv):
        self.env = env

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    def reset(self, rng: jax.Array, perturbations: pert.Perturbation) -> State:
        """Fresh episodes for every robot; robot i carries `perturbations[i]`."""
        n = num_robots(perturbations)
        state = jax.vmap(self.env.reset)(jax.random.split(rng, n), perturbations)
        zeros = jnp.zeros(n)
        state.info.update(score=zeros, nonfinite_resets=zeros)
        state.metrics.update(episode_score=zeros, episode_done=zeros, nonfinite=zeros)
        return state

    def step(self, state: State, actions: jax.Array) -> State:
        """Step every robot; restart finished or blown-up robots with fresh episodes."""
        nxt = jax.vmap(self.env.step)(state, actions)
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
        fresh = jax.vmap(self.env.reset)(keys[:, 1], nxt.info["perturbation"])
        info = {**nxt.info, "rng": keys[:, 0], "truncation": truncation}
        restart = done > 0

        def pick(a: jax.Array, b: jax.Array) -> jax.Array:
            return jnp.where(restart.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

        core = ("target", "target_yaw", "block_pos", "block_yaw", "steps")
        data = jax.tree.map(pick, fresh.pipeline_state, data)
        for k in core:
            info[k] = pick(fresh.info[k], info[k])
        info["score"] = jnp.where(restart, 0.0, score)
        info["nonfinite_resets"] = state.info["nonfinite_resets"] + bad
        metrics = {
            **nxt.metrics,
            "episode_score": jnp.where(restart, score, 0.0),
            "episode_done": done,
            "nonfinite": bad,
        }
        return nxt.replace(
            pipeline_state=data, obs=pick(fresh.obs, nxt.obs), reward=reward, done=done, metrics=metrics, info=info
        )
