"""Pieces the `companion` commands share: argument types that leave the verdict to
companion.mission.load.apply_overrides (so a bad flag is its one line), and loading a mission with the
flags applied, reporting a bad file or flag in one line on stderr."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from companion.mission.schema import Mission


def integer_or_text(text: str) -> int | str:
    """An int, or the text itself so apply_overrides reports it in one line."""
    try:
        return int(text)
    except ValueError:
        return text


def number_or_text(text: str) -> float | str:
    """A float, or the text itself so apply_overrides reports it in one line."""
    try:
        return float(text)
    except ValueError:
        return text


def load_mission_with_overrides(command: str, path: str, **overrides: Any) -> Mission | None:
    """companion.mission.load.load_mission(path) with apply_overrides(**overrides); on a bad file or
    flag, print `companion COMMAND: file:line: field: what is wrong` (or the OS error) on stderr
    and return None (the caller exits 2)."""
    from companion.mission.load import MissionError, apply_overrides, load_mission

    try:
        return apply_overrides(load_mission(path), **overrides)
    except MissionError as exc:
        print(f"companion {command}: {exc}", file=sys.stderr)
        return None
    except OSError as exc:
        print(f"companion {command}: {path}: {exc.strerror or exc}", file=sys.stderr)
        return None
