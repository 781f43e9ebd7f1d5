"""The physical limit: a scripted controller that knows its robot's error and the true state.

It moves the commanded target straight at the block's centre, at most `max_step` per axis per
control step (the reach ends at the block's surface, within `success_distance`), less the bias it
knows: the true fingertip's offset from the one the arm believes it has (encoders, base), so
that the arm's own tracking of the target (IK on the believed angles) brings the true fingertip
to the block. Steering the target rather than the fingertip keeps the arm's lag from
overshooting. It cancels the known mean command error (OF's offset, OV's mean U[m, 2m]) from
what it sends. It reads the
simulator, not the observation, so sensing errors (IF/IV), encoder errors (EF/EV) and a
displaced base (BF) do not mislead it; what it cannot undo is what the arm cannot do: a command
error larger than `max_step` leaves no action that stops the fingertip, and a random one still
jitters it. Command delays (DO) it does not compensate. Where it succeeds every time, the task is
possible for that robot; below that, its success is one controller's, a lower bound of what is
possible, not a ceiling: a learner can exceed it (under OV at 5 mm, a push of U[5, 10] mm per step
against a 5 mm step, it drives straight at the block and succeeds 0.46, where learned policies do
better).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State

from kuka_mjx.envs.episodes import Act
from kuka_mjx.envs.reach import ReachEnv


def limit_controller(env: ReachEnv) -> Act:
    """act(batch state) -> actions of the scripted limit, for `run_episodes`."""
    if env.config.action_mode != "full":
        raise ValueError("the scripted limit commands x, y and z: it needs action_mode 'full'")
    step = env.config.max_step

    def one(state: State) -> jax.Array:
        p = state.info["perturbation"]
        believed = env.ids.read(state.pipeline_state)["fingertip_pos"]  # what IK drives to the target
        bias = env.fingertip(state) - believed
        wanted = jnp.clip(state.info["block_pos"] - bias - state.info["target"], -step, step)
        error = p.act_offset + (p.act_noise_low + p.act_noise_high) / 2  # the command error's mean
        return jnp.concatenate([jnp.clip((wanted - error) / step, -1.0, 1.0), jnp.zeros(1)])

    return jax.vmap(one)
