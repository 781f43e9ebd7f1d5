"""Deterministic evaluation episodes of any controller: the loop PPO's evaluation, the dose
controls and the scripted physical limit share.

`run_episodes(env, perturbations, rng, episodes, act)` runs `episodes` episodes per robot, each
robot under its own perturbation (the groups follow its `perturbed` flags), with fresh blocks and
no auto-reset: an episode ends once, at success, at the time limit or when its state turns
non-finite. `act(state)` maps the batch's state to its actions: a policy reads `state.obs`, a
privileged controller may read the simulator (`state.info`, `state.pipeline_state`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.wrappers import RobotBatch

Act = Callable[[State], jax.Array]


def run_episodes(
    env: Env, perturbations: pert.Perturbation, rng: jax.Array, episodes: int, act: Act
) -> dict[str, jax.Array]:
    """`{group}_score / _score_std / _success / _length` for all robots and the clean and perturbed
    groups (nan for a group without robots), over `episodes` episodes per robot."""
    copies = jax.tree.map(lambda x: jnp.concatenate([x] * episodes), perturbations)
    batch = RobotBatch(env, copies)
    state = batch.reset(rng)
    zeros = jnp.zeros(batch.num_robots)
    max_steps = env.config.max_episode_steps

    def cond(c: tuple[Any, ...]) -> jax.Array:
        _, active, *_, t = c
        return (active.sum() > 0) & (t < max_steps)

    def body(c: tuple[Any, ...]) -> tuple[Any, ...]:
        state, active, score, length, success, t = c
        state = batch.step(state, act(state))
        reward = jnp.nan_to_num(state.reward, nan=0.0)
        score = score + active * reward
        length = length + active
        success = jnp.maximum(success, active * state.metrics["success"])
        active = active * (1.0 - state.done) * jnp.isfinite(state.obs).all(-1)
        return state, active, score, length, success, t + 1

    init = (state, jnp.ones_like(zeros), zeros, zeros, zeros, jnp.zeros((), jnp.int32))
    _, _, score, length, success, _ = jax.lax.while_loop(cond, body, init)
    out: dict[str, jax.Array] = {}
    for group, mask in batch.group_masks().items():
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
