"""Command-line helpers shared by train.py, sweeps/ and the kuka_mjx tools: parsers of numbers and
names. Nothing here imports MuJoCo (rollout chooses its GL backend first); the options of a
training run are runs/options.py's."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from typing import NoReturn

from kuka_mjx import perturbations as pert
from kuka_mjx import validate


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors and exit code 2."""

    def error(self, message: str) -> NoReturn:
        # argparse echoes unrecognized arguments raw; a typed newline must not split the line.
        shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)
        self.exit(2, f"{self.prog}: error: {shown}\n")


# ASCII only: Python's int() and float() also read Unicode digits ('٥' is 5) and surrounding
# whitespace, so a mistyped option would otherwise run under a different name than was typed.
_INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
_FLOAT = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)


def steps(text: str) -> int:
    """A whole number of environment steps in [1, MAX_STEPS]; '4e6' is allowed."""
    if not _FLOAT.fullmatch(text):
        raise argparse.ArgumentTypeError(f"not a number: {text!r}")
    value = float(text)
    if not math.isfinite(value) or not 1 <= value <= validate.MAX_STEPS:
        raise argparse.ArgumentTypeError(f"must be a whole number of steps in [1, {validate.MAX_STEPS:.0e}]: {text!r}")
    if value != int(value):
        raise argparse.ArgumentTypeError(f"not a whole number of steps: {text!r}")
    return int(value)


def integer(text: str) -> int:
    """An ASCII integer (range checks are `bounded`'s and the validate layer's)."""
    if not _INT.fullmatch(text) or len(text) > 30:
        raise ValueError(text)  # argparse: "invalid integer value: 'many'"
    return int(text)


def number(text: str) -> float:
    """An ASCII finite decimal number (no 'nan', 'inf', or numbers that overflow to inf)."""
    if not _FLOAT.fullmatch(text) or not math.isfinite(float(text)):
        raise ValueError(text)  # argparse: "invalid number value: 'nan'"
    return float(text)


def bounded(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an ASCII integer in [lo, hi]."""

    def parse(text: str) -> int:
        value = integer(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo:,}, {hi:,}]: {text!r}")
        return value

    parse.__name__ = "integer"  # argparse names the type in its message
    return parse


def add_config_option(parser: argparse.ArgumentParser, flag: str, help: str) -> None:
    """A numeric TrainConfig option (None = not given), parsed within its bound in
    validate.CONFIG_BOUNDS: train.py and sweeps.run take exactly the same values."""
    _, lo, hi = validate.CONFIG_BOUNDS[flag]
    if flag in STEP_OPTIONS:  # env-step counts also read as '4e6'
        assert (lo, hi) == (1, validate.MAX_STEPS), flag
        parser.add_argument(flag, type=steps, help=help)
    else:
        parser.add_argument(flag, type=bounded(lo, hi), help=help)


# The options given in env steps (`steps` parses them).
STEP_OPTIONS = ("--steps", "--eval-every")


def magnitude(text: str) -> float:
    """An argparse type: a perturbation magnitude in [0, the largest any kind takes]; each kind's own
    bound (1 m for the paper's kinds, MAX_DELAY steps for a delay, ...) is checked with the scenario."""
    value = number(text)
    if not 0 <= value <= pert.MAX_ANY_MAGNITUDE:
        raise argparse.ArgumentTypeError(
            f"must be in [0, {pert.MAX_ANY_MAGNITUDE:g}] (1 m for the paper's kinds; each kind's own bound): {text!r}"
        )
    return value


magnitude.__name__ = number.__name__ = "number"
