"""How far the last reach's reading moves from the calibration check's under an error.

    python -m kuka_mjx.study.reading_shift EF 0.1 [--robots 60] [--seed 0]

Both observations read the same thing, the fingertip a robot measures less the one it believes it
has: the calibration check (observation `calibration`) at each episode's start pose, the last
reach's reading (observation `last-reach`) where the robot's last reach ended. Under a base error
(BF) the two are the same vector at every pose; under an encoder error (EF) the difference depends
on the arm's pose, so a policy fed the last reach's reading sees something other than the check
would show it. This plays one reach per robot with the scripted controller (envs/scripted.py, which
knows its error), noise-free, every robot under the error, and prints how far, in mm, the reading
where that reach ended lies from the check's at the start pose: min, median and max over robots,
and how often the controller's reaches reach the block (one more per robot, `run_episodes`' scored
one: another block), since a reach that misses ends somewhere else. docs/dose/README.md quotes it.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable

import jax
import numpy as np

from kuka_mjx import cli, validate
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.episodes import run_episodes, scored_start
from kuka_mjx.envs.reach import ReachEnv
from kuka_mjx.envs.reach_config import ReachConfig
from kuka_mjx.envs.scripted import limit_controller
from kuka_mjx.envs.wrappers import RobotBatch


def shifts(kind: str, magnitude: float, robots: int = 60, seed: int = 0) -> tuple[np.ndarray, float]:
    """Each robot's |last reach's reading − the check's at the start pose| in metres, after one
    scripted reach from the start pose, and the scripted controller's success (one more reach per robot)."""
    sensor_size, ended, start, reached = _programs()
    perturbations = pert.scenario(f"{kind}{robots}", robots, magnitude).stacked(sensor_size)
    rng = jax.random.PRNGKey(seed)
    moved = np.asarray(ended(perturbations, rng)) - np.asarray(start(perturbations, rng))
    return np.linalg.norm(moved, axis=1), float(reached(perturbations, rng))


@functools.cache
def _programs() -> tuple[int, Callable, Callable, Callable]:
    """The three jitted programs, compiled once for every kind and magnitude (the error is data)."""

    def env(observation: str) -> ReachEnv:
        return ReachEnv(dataclasses.replace(ReachConfig(), observation=observation, calibration_noise=0.0))

    remembering, checking = env("last-reach"), env("calibration")
    act = limit_controller(remembering)

    def ended(perturbations: pert.Perturbation, rng: jax.Array) -> jax.Array:
        # scored_start plays one unscored reach, then starts the next episode observing where it ended
        return scored_start(RobotBatch(remembering, perturbations), rng, act).info["last_reach"]

    def start(perturbations: pert.Perturbation, rng: jax.Array) -> jax.Array:
        return RobotBatch(checking, perturbations).reset(rng).info["calibration"]

    def reached(perturbations: pert.Perturbation, rng: jax.Array) -> jax.Array:
        return run_episodes(remembering, perturbations, rng, 1, act)["all_success"]

    return remembering.sensor_size, jax.jit(ended), jax.jit(start), jax.jit(reached)


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m kuka_mjx.study.reading_shift", description=__doc__.split("\n")[0])
    p.add_argument("kind", choices=pert.KINDS, help="the error kind")
    p.add_argument("magnitude", type=cli.magnitude, help="its magnitude, in the kind's own unit")
    p.add_argument(
        "--robots", type=cli.bounded(1, validate.MAX_ROBOTS), default=60, help="robots, one reach each (default 60)"
    )
    p.add_argument("--seed", type=cli.bounded(0, validate.MAX_SEED), default=0, help="the blocks' draw (default 0)")
    args = p.parse_args(argv)
    try:
        d, reached = shifts(args.kind, args.magnitude, args.robots, args.seed)
    except ValueError as e:  # a magnitude out of the kind's bounds, a kind the scripted controller cannot drive
        print(f"kuka_mjx.study.reading_shift: {e}", file=sys.stderr)
        return 2
    mm = d * 1000
    print(
        f"{args.kind} at {args.magnitude:g}, {args.robots} robots: the last reach's reading lies "
        f"{mm.min():.1f} / {np.median(mm):.1f} / {mm.max():.1f} mm (min / median / max) from the check's "
        f"at the start pose; the controller's reaches reach the block {reached:.0%} of the time"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
