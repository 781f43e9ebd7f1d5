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
