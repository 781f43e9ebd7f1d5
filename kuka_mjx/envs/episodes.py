"""Deterministic evaluation episodes of any controller: the loop PPO's evaluation, the dose
controls and the scripted physical limit share.

`run_episodes(env, perturbations, rng, episodes, act)` runs `episodes` episodes per robot, each
robot under its own perturbation (the groups follow its `perturbed` flags), with fresh blocks and
no auto-reset: an episode ends once, at success, at the time limit or when its state turns
non-finite. `act(state)` maps the batch's state to its actions: a policy reads `state.obs`, a
privileged controller may read the simulator (`state.info`, `state.pipeline_state`).

An observation that remembers the last episode (the task's `memory_fields`: "last-reach") would
see nothing in a fresh one, which no robot in training does after its first: each robot then plays
`unscored` episodes first (one by default), each starting from what the last left, and the scored
one starts from what the last of them left. With one, the scored reach is a robot's second, whose
reading comes from where its first, blind, reach ended; with two, its third; with none, the blind
first itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from kuka_mjx import perturbations as pert
from kuka_mjx.envs.wrappers import RobotBatch, memory_fields

Act = Callable[[State], jax.Array]


def run_episodes(
    env: Env, perturbations: pert.Perturbation, rng: jax.Array, episodes: int, act: Act, unscored: int = 1
) -> dict[str, jax.Array]:
    """`{group}_score / _score_std / _success / _length` for all robots and the clean and perturbed
    groups (nan for a group without robots), over `episodes` episodes per robot; for an observation
    that remembers the last episode, each after `unscored` unscored ones (scored_start)."""
    copies = jax.tree.map(lambda x: jnp.concatenate([x] * episodes), perturbations)
    batch = RobotBatch(env, copies)
    score, length, success, _ = _play(batch, scored_start(batch, rng, act, unscored), act, ())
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


def scored_start(batch: RobotBatch, rng: jax.Array, act: Act, unscored: int = 1) -> State:
    """The state a scored episode starts from: a fresh reset, or, for an observation that remembers
    the last episode (the task's `memory_fields`), a fresh reset observing what the last of
    `unscored` unscored episodes of `act` left, each of them starting from what the one before left."""
    if unscored < 0:
        raise ValueError(f"unscored episodes must be >= 0, got {unscored}")
    state = batch.reset(rng)
    task = batch.unwrapped
    memory = memory_fields(task)
    for k in range(unscored if memory else 0):  # a fresh block each time; the memory carries on
        *_, left = _play(batch, state, act, memory)
        state = batch.reset(jax.random.fold_in(rng, k + 1))
        info = {**state.info, **left}
        state = state.replace(info=info, obs=task.with_memory(state.obs, info))
    return state


def _play(
    batch: RobotBatch, state: State, act: Act, memory: tuple[str, ...]
) -> tuple[jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """One episode per robot from `state`: each robot's score, length and success, and the
    `memory` fields of its info as the step that ended its episode left them."""
    zeros = jnp.zeros(batch.num_robots)
    max_steps = batch.unwrapped.config.max_episode_steps

    def cond(c: tuple[Any, ...]) -> jax.Array:
        _, active, *_, t = c
        return (active.sum() > 0) & (t < max_steps)

    def body(c: tuple[Any, ...]) -> tuple[Any, ...]:
        state, active, score, length, success, left, t = c
        state = batch.step(state, act(state))
        reward = jnp.nan_to_num(state.reward, nan=0.0)
        score = score + active * reward
        length = length + active
        success = jnp.maximum(success, active * state.metrics["success"])
        ends = active * state.done > 0  # a finished robot goes on stepping: keep what its last step left
        left = {k: jnp.where(ends.reshape(-1, *(1,) * (v.ndim - 1)), state.info[k], v) for k, v in left.items()}
        active = active * (1.0 - state.done) * jnp.isfinite(state.obs).all(-1)
        return state, active, score, length, success, left, t + 1

    left = {k: state.info[k] for k in memory}
    init = (state, jnp.ones_like(zeros), zeros, zeros, zeros, left, jnp.zeros((), jnp.int32))
    _, _, score, length, success, left, _ = jax.lax.while_loop(cond, body, init)
    return score, length, success, left
