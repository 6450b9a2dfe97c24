"""argparse ``type=`` checkers shared by the command lines (`companion`'s commands and
`sitl-sim`): a bad value becomes argparse's one-line usage error naming the value."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TypeVar

_N = TypeVar("_N", int, float)


def _checked(text: str, parse: Callable[[str], _N], kind: str, ok: Callable[[_N], bool], needs: str) -> _N:
    try:
        x = parse(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
    if not ok(x):
        raise argparse.ArgumentTypeError(f"{text!r} must be {needs}")
    return x


def positive_number(text: str) -> float:
    """A finite float > 0."""
    return _checked(text, float, "a number", lambda x: x > 0 and math.isfinite(x), "a positive number")


def non_negative_number(text: str) -> float:
    """A finite float >= 0."""
    return _checked(text, float, "a number", lambda x: x >= 0 and math.isfinite(x), ">= 0")


def positive_integer(text: str) -> int:
    """An int >= 1."""
    return _checked(text, int, "an integer", lambda n: n >= 1, "a positive integer")
