"""Command-line helpers shared by train.py, sweeps/ and the kuka_mjx tools."""

from __future__ import annotations

import argparse
from typing import Any, NoReturn


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def steps(text: str) -> int:
    """A whole number of environment steps; '4e6' is allowed."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != int(value):
        raise argparse.ArgumentTypeError(f"not a whole number of steps: {text!r}")
    return int(value)


def config_from_options(args: argparse.Namespace, fields: dict[str, str], preset: str | None) -> Any:
    """A TrainConfig from `preset` and the options that were given (None = not given).

    `fields` maps option names to TrainConfig's flat field names; given options beat the preset.
    """
    from kuka_mjx.runs.config import DEFAULT_PRESET, PRESETS, TrainConfig

    given = {field: getattr(args, opt) for opt, field in fields.items() if getattr(args, opt) is not None}
    return TrainConfig.of(**{**PRESETS[preset or DEFAULT_PRESET], **given})


def add_arm_options(parser: argparse.ArgumentParser) -> None:
    """--arm and --joint-speed: which arm model moves the joints, and how fast (None = not given)."""
    from kuka_mjx.envs.reach import ARM_MODELS

    parser.add_argument(
        "--arm",
        choices=ARM_MODELS,
        help="kinematic: joints follow the original's PyBullet position control; dynamic: MuJoCo position "
        "servos (default kinematic)",
    )
    parser.add_argument(
        "--joint-speed",
        type=joint_speed,
        metavar="{original,rated}",
        help="joint speed caps: the original's 0.35 rad/s, or the LBR iiwa 14's rated speeds (default original)",
    )


def joint_speed(text: str) -> tuple[float, ...]:
    """argparse type: a named set of joint speed caps (envs.reach.JOINT_SPEEDS) as its rad/s values."""
    from kuka_mjx.envs.reach import JOINT_SPEEDS

    if text not in JOINT_SPEEDS:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(JOINT_SPEEDS)})")
    return JOINT_SPEEDS[text]
