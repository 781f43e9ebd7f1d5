"""The options of a training run, defined once for train.py and sweeps.run (same names, same bounds).

Every option defaults to None (not given), so --resume can tell given options from defaults.
A run's config is built in one order: the defaults, then the preset (a named override set,
runs.config.PRESETS), then `--set FIELD=VALUE` overrides, then the named options. `--set` reaches
every field of the run, the task and the agent by its flat name (`update_epochs=2`,
`max_step=0.004`, `policy_hidden=32,32`, `magnitude=none`), its value read by the field's declared
type and the whole config then checked (TrainConfig.check): nothing a config.json could not hold.

Why not a generated CLI (tyro, simple-parsing)? They rename every option after the dataclass
nesting (`--env.max-episode-steps`), which breaks every command line and script written so far,
and print multi-line usage errors where these commands promise one line and exit 2.
"""

from __future__ import annotations

import argparse
import types
import typing
from typing import Any

from kuka_mjx import cli
from kuka_mjx import perturbations as pert
from kuka_mjx.envs.reach import ACTION_MODES, ARM_MODELS, JOINT_SPEEDS, OBSERVATIONS
from kuka_mjx.runs.config import DEFAULT_PRESET, PRESETS, TrainConfig, field_types

# option dest -> TrainConfig flat field: the options both commands take
SHARED = {
    "steps": "total_steps",
    "robots": "robots",
    "max_episode_steps": "max_episode_steps",
    "action_mode": "action_mode",
    "arm": "arm",
    "joint_speed": "max_joint_speed",
    "observation": "observation",
    "magnitudes": "magnitudes",
    "eval_every": "eval_every",
    "eval_episodes": "eval_episodes",
}
# Fields a sweep sets per run from --scenarios / --seeds / --magnitudes-grid, never from --set.
PER_RUN = ("scenario", "seed", "magnitude")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """The shared options (see SHARED), --preset and --set."""
    cli.add_config_option(p, "--steps", "total environment steps over all robots, e.g. 4e6 (default 4e6)")
    cli.add_config_option(p, "--robots", "robots sharing the policy (default 30)")
    cli.add_config_option(p, "--max-episode-steps", "episode time limit in control steps (default 1200)")
    p.add_argument(
        "--action-mode", choices=ACTION_MODES, help="full: [dx,dy,dz,dyaw]; xy-descend: the released code's "
        "(default full)"
    )  # fmt: skip
    p.add_argument(
        "--arm",
        choices=ARM_MODELS,
        help="kinematic: joints follow the original's PyBullet position control; dynamic: MuJoCo position "
        "servos (default kinematic)",
    )
    p.add_argument(
        "--joint-speed",
        type=joint_speed,
        metavar="{original,rated}",
        help="joint speed caps: the original's 0.35 rad/s, or the LBR iiwa 14's rated speeds (default original)",
    )
    p.add_argument(
        "--observation",
        choices=OBSERVATIONS,
        help="paper: the original's 9 observations; history: + the last action sent and the sensed gripper "
        "displacement since the step before, so a robot can infer its own error; oracle: + its true mean "
        "command and sensing errors (privileged: an upper bound); group: + 1 if the robot carries an error, "
        "else 0 (privileged); calibration: + a check made at the episode's start, the measured less the believed "
        "fingertip (reads encoder and base errors); last-reach: + the same difference measured where the "
        "robot's previous reach ended (zero before its first ends) (default paper)",
    )
    sets = "; ".join(f"{s.name}: {s.description}" for s in pert.MAGNITUDE_SETS.values())
    p.add_argument(
        "--magnitudes",
        choices=sorted(pert.MAGNITUDE_SETS),
        help=f"default magnitudes of the paper's scenarios ({sets}) (default {pert.DEFAULT_MAGNITUDES})",
    )
    cli.add_config_option(p, "--eval-every", "environment steps between evaluations (default 4e5)")
    cli.add_config_option(p, "--eval-episodes", "deterministic evaluation episodes per robot (default 2)")
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="a named set of field values: " + "; ".join(f"{k}: {_preset_text(k)}" for k in sorted(PRESETS))
        + f" (default {DEFAULT_PRESET})",
    )  # fmt: skip
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        type=override,
        metavar="FIELD=VALUE",
        help="set any field of the run, task or agent by its name, e.g. --set update_epochs=4 --set "
        "policy_hidden=32,32 (repeatable; fields: train.py --fields)",
    )


def _preset_text(name: str) -> str:
    fields = PRESETS[name]
    return ", ".join(f"{k}={value_text(v)}" for k, v in fields.items()) or "the defaults"


def value_text(v: Any) -> str:
    """A field's value as --set reads it: tuples comma-separated, None as none."""
    if isinstance(v, tuple):
        return ",".join(map(str, v))
    return "none" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


def type_text(hint: Any) -> str:
    """A declared type in words (`float | None`, `one of 'full', 'xy-descend'`, `tuple of int`)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return "one of " + ", ".join(args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_text(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"{type_text(args[0])},..."
        return ",".join(type_text(a) for a in args)
    return "none" if hint is type(None) else getattr(hint, "__name__", str(hint))


def joint_speed(text: str) -> tuple[float, ...]:
    """argparse type: a named set of joint speed caps (envs.reach.JOINT_SPEEDS) as its rad/s values."""
    if text not in JOINT_SPEEDS:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(JOINT_SPEEDS)})")
    return JOINT_SPEEDS[text]


def override(text: str) -> tuple[str, Any]:
    """argparse type of --set: 'FIELD=VALUE' -> (flat field name, value of the field's declared type)."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    types = field_types()
    if not sep or name not in types:
        near = [f for f in types if name and (name in f or f in name)]
        hint = f" (did you mean {', '.join(near[:3])}?)" if near else " (train.py --fields lists them)"
        raise argparse.ArgumentTypeError(f"{text!r} is not FIELD=VALUE with a field of the config{hint}")
    try:
        return name, parse_value(raw.strip(), types[name])
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{name}: {e}") from None


def parse_value(raw: str, hint: Any) -> Any:
    """`raw` as a value of the declared type `hint` (int, float, bool, str, a Literal, None, tuples)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if raw.lower() not in ("true", "false"):
            raise ValueError(f"expected true or false, got {raw!r}")
        return raw.lower() == "true"
    if hint is int:
        try:
            return cli.steps(raw) if "e" in raw.lower() else cli.integer(raw)
        except (ValueError, argparse.ArgumentTypeError):
            raise ValueError(f"expected a whole number, got {raw!r}") from None
    if hint is float:
        try:
            return cli.number(raw)
        except ValueError:
            raise ValueError(f"expected a finite number, got {raw!r}") from None
    if hint is str:
        return raw
    if origin is typing.Literal:
        if raw not in args:
            raise ValueError(f"expected one of {', '.join(args)}, got {raw!r}")
        return raw
    if hint is type(None):
        if raw.lower() != "none":
            raise ValueError(f"expected none, got {raw!r}")
        return None
    if origin in (typing.Union, types.UnionType):
        errors = []
        for a in args:
            try:
                return parse_value(raw, a)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError("; ".join(errors))
    if origin is tuple:
        items = [x.strip() for x in raw.split(",")] if raw else []
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(parse_value(x, args[0]) for x in items)
        if len(items) != len(args):
            raise ValueError(f"expected {len(args)} comma-separated values, got {raw!r}")
        return tuple(parse_value(x, a) for x, a in zip(items, args))
    raise ValueError(f"cannot read a value of type {hint}")


def config_from(args: argparse.Namespace, fields: dict[str, str], per_run: bool = True) -> TrainConfig:
    """The config of the given options: defaults < preset < --set < named options (`fields`: option dest
    -> flat field). `per_run` False (a sweep): --set may not name a field the sweep sets per run."""
    overrides = dict(args.overrides or [])
    if not per_run:
        for name in PER_RUN:
            if name in overrides:
                raise ValueError(f"--set {name}=...: a sweep sets it per run (--scenarios, --seeds, --magnitudes-grid)")
    given = {field: getattr(args, opt) for opt, field in fields.items() if getattr(args, opt) is not None}
    for field, value in given.items():
        if field in overrides and overrides[field] != value:
            shown = value_text(overrides[field])
            raise ValueError(f"--set {field}={shown} contradicts its option's value {value_text(value)}")
    config = TrainConfig.of(**{**PRESETS[args.preset or DEFAULT_PRESET], **overrides, **given})
    if per_run:  # a sweep's shared config has no scenario of its own yet: each run's is checked
        config.check()
    return config
