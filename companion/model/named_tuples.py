"""`from_fields(cls)`: the cheap constructor of a NamedTuple built every control step."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TypeVar, cast

__all__ = ["from_fields"]

_T = TypeVar("_T", bound=tuple[object, ...])


def from_fields(cls: type[_T]) -> Callable[[tuple[object, ...]], _T]:
    """`cls` from all its fields, in order, as one tuple, without the Python frame of the
    NamedTuple's generated __new__ (tuple.__new__ is what that __new__ calls): about half the
    cost, for ModeStep, StepOutput and AttitudeTargetNedFrd, built every control step. No
    defaults and no count check: the caller passes every field."""
    return cast(Callable[[tuple[object, ...]], _T], partial(tuple.__new__, cls))
