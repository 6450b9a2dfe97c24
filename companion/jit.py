"""The one numba switch of companion (the control laws' kernels, the run log's float text, the
Monte Carlo disturbance recursion; sitl_sim.plant has its own, being independent of companion):
`jit` compiles a function with numba
(`njit(cache=True)`, no fastmath, so every float operation rounds as in CPython) when numba is
importable and CARGO_DQ_NO_JIT is not set in the environment; otherwise it returns the function
unchanged (plain Python, the same results, several times slower). Typed, so the kernels keep their
signatures for mypy."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TypeVar, cast

__all__ = ["JIT", "jit"]

_F = TypeVar("_F", bound=Callable[..., object])

JIT = False


def _plain(fn: _F) -> _F:
    return fn


jit: Callable[[_F], _F] = _plain
if not os.environ.get("CARGO_DQ_NO_JIT"):
    try:
        from numba import njit as _njit

        def _compiled(fn: _F) -> _F:
            # no fastmath: no reassociation, no fused multiply-add, IEEE rounding as in CPython
            return cast(_F, _njit(cache=True, fastmath=False)(fn))

        jit = _compiled
        JIT = True
    except ImportError:  # pragma: no cover - numba is a core dependency
        pass
