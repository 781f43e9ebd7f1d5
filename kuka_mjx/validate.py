"""The bottom validation layer every entry point goes through (train, sweeps, evaluate, rollout,
export, bench, the Gymnasium env): numbers finite and within sane bounds, names ASCII and exact.
It imports nothing of the project: a config checks itself with these (TrainConfig.check,
envs.reach.check_fields).

Each bound says why it is what it is. They are far beyond any real study, and exist so that a
typo (`--steps 1e30`, `--robots 1000000000000`) is a one-line error before any work instead of
a MemoryError, an OverflowError or a run with an ETA of 10^26 s. Errors are ValueError (bad
value) or TypeError (wrong type), with the message the command line prints.
"""

from __future__ import annotations

import functools
import math
import numbers
import types
import typing
from typing import Any

# 1e11 env steps: ~3 years at the ~1,000 env-steps/s of a 2-core CPU, ~12 days at 10^5/s on a
# GPU; 25,000x the paper's 4e6. Also keeps every count well inside int64.
MAX_STEPS = 10**11
# 4096 robots: the benchmark's largest batch (kuka_mjx.bench measures 1-4096), 137x the paper's
# 30; the vmapped simulation state grows linearly with it.
MAX_ROBOTS = 4096
# JAX's PRNGKey keeps 32 bits of the seed (x64 off); a larger seed overflows or aliases.
MAX_SEED = 2**32 - 1
# 1000 deterministic episodes per robot: 50x evaluate's default 20 (the standard error is
# then below 0.016 per robot); the evaluation is one compiled loop of episodes x length.
MAX_EPISODES = 1000
# 100,000 control steps per episode: 83x the task's 1200-step limit.
MAX_EPISODE_STEPS = 100_000
# 240 physics steps per control step: one second of the 240 Hz simulation per action (the
# task uses 1); a loop count, so a damaged policy.json cannot make a rollout run for ever.
MAX_ACTION_REPEAT = 240
# Perturbations are in metres (observation offsets, commanded displacement errors): 1 m is
# more than the iiwa's 0.8 m reach, so a larger error is no longer a sensing/actuation error
# of this arm (and 3e38 overflows float32 to inf).
MAX_MAGNITUDE = 1.0
# 4096 pixels: the largest offscreen framebuffer OSMesa and common GL drivers allocate.
MAX_FRAME = 4096

# option name -> (TrainConfig flat field, lowest, highest)
CONFIG_BOUNDS: dict[str, tuple[str, int, int]] = {
    "--steps": ("total_steps", 1, MAX_STEPS),
    "--eval-every": ("eval_every", 1, MAX_STEPS),
    "--robots": ("robots", 1, MAX_ROBOTS),
    "--seed": ("seed", 0, MAX_SEED),
    "--eval-episodes": ("eval_episodes", 1, MAX_EPISODES),
    "--max-episode-steps": ("max_episode_steps", 1, MAX_EPISODE_STEPS),
}


def whole(flag: str, value: Any, lo: int, hi: int) -> int:
    """`value` as an int in [lo, hi]; TypeError for a non-integer type, ValueError out of range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{flag} must be a whole number, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{flag} must be in [{lo:,}, {hi:,}], got {value:,}")
    return int(value)


def real(flag: str, value: Any, lo: float, hi: float) -> float:
    """`value` as a finite float in [lo, hi]; TypeError for a non-number, ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{flag} must be a number, got {value!r}")
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ValueError(f"{flag} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def name(flag: str, value: Any) -> str:
    """An exact ASCII name: no whitespace, control or non-ASCII characters (they would end up in
    directory names, and Unicode digits read as other numbers)."""
    if not isinstance(value, str):
        raise TypeError(f"{flag} must be a string, got {value!r}")
    if not value or not value.isascii() or not value.isprintable() or value != value.strip() or " " in value:
        raise ValueError(f"{flag} {value!r} is not a valid name (ASCII letters, digits and '-' only)")
    return value


@functools.cache
def declared_types(*classes: type) -> dict[str, Any]:
    """Field name -> declared type (annotations resolved: Literal choices, unions, tuples)."""
    hints: dict[str, Any] = {}
    for cls in classes:
        hints.update(typing.get_type_hints(cls))
    return hints


def conforms(value: Any, hint: Any) -> bool:
    """Does a value read from a file (JSON) have the declared type `hint`? A bool is no int
    here and a float must be finite; a kind of type not handled refuses rather than passes."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if hint is str:
        return isinstance(value, str)
    if hint is type(None):
        return value is None
    if origin is typing.Literal:
        return isinstance(value, str) and value in args
    if origin in (typing.Union, types.UnionType):
        return any(conforms(value, a) for a in args)
    if origin is tuple and isinstance(value, tuple):
        if len(args) == 2 and args[1] is Ellipsis:
            return all(conforms(v, args[0]) for v in value)
        return len(value) == len(args) and all(conforms(v, a) for v, a in zip(value, args))
    return False


def describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        return "one of " + ", ".join(map(repr, typing.get_args(hint)))
    return hint.__name__ if origin is None else str(hint)


def check_types(fields: dict[str, Any], hints: dict[str, Any]) -> None:
    """Every entry of `fields` has its declared type in `hints`; a TypeError naming the first that has not."""
    for k, v in fields.items():
        if not conforms(v, hints[k]):
            shown = repr(v) if len(repr(v)) <= 60 else repr(v)[:57] + "..."
            raise TypeError(f"field {k!r} is {shown}, expected {describe(hints[k])}")
