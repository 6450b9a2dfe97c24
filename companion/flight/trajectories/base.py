"""What every trajectory shares: the `Trajectory` protocol, `TrajectoryError`, the
derivative tuple, parameter checks, and `Hold` (a fixed point). Pure: no I/O."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from companion.errors import CargoDqError
from companion.jit import jit
from companion.model.state import ZERO3, Reference, Vec3

# rest-to-rest peak speed of s(τ) per unit distance and unit time
MIN_JERK_PEAK = 15.0 / 8.0  # 1.875: max of 30τ²(1−τ)² at τ = 1/2
MIN_SNAP_PEAK = 35.0 / 16.0  # 2.1875: max of 140τ³(1−τ)³ at τ = 1/2


class TrajectoryError(CargoDqError, ValueError):
    """Bad trajectory parameters; `field` names the parameter (str: `field: message`)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message, field=field)


@runtime_checkable
class Trajectory(Protocol):
    @property
    def duration_s(self) -> float: ...  # read-only: implementations may compute it

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference: ...
    # `t_s` is the trajectory's own (local) time; `stamp_s` the `Reference.t_s` to give the sample
    # (the mode machine's clock; default `t_s`), so a caller on another clock builds one Reference

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None: ...
    # rows i..j−1 of `out` (n × 9): position, velocity and acceleration of `sample` at the local
    # times max(0, (t_s + offsets_s[k]) − t0_s), the same numbers bit for bit, without building
    # a Reference per sample (the preview's window: companion.flight.mode_plan.planned_window)


Window = npt.NDArray[np.float64]


def fill_pva_by_sampling(traj: Trajectory, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float,
                         out: Window) -> None:
    """`Trajectory.fill_pva` from `traj.sample`, for trajectories without a compiled one."""
    for k in range(i, j):
        t_abs = t_s + float(offsets_s[k])
        r = traj.sample(max(0.0, t_abs - t0_s), t_abs)
        out[k, 0:3] = r.pos_enu_m
        out[k, 3:6] = r.vel_enu_m_s
        out[k, 6:9] = r.acc_enu_m_s2


Derivs = tuple[Vec3, Vec3, Vec3, Vec3, Vec3]  # position, velocity, acceleration, jerk, snap


@jit
def put_pva(out: Window, n: int, d: Derivs) -> None:
    """Row n of a preview window (`Trajectory.fill_pva`): d's position, velocity, acceleration."""
    for c in range(3):
        out[n, c] = d[0][c]
        out[n, 3 + c] = d[1][c]
        out[n, 6 + c] = d[2][c]


def add3(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def scale3(k: float, a: Vec3) -> Vec3:
    return (k * a[0], k * a[1], k * a[2])


def make_reference(t_s: float, d: Derivs, yaw: float, yaw_rate: float, target: str) -> Reference:
    # positional: a sample per control step, and keyword arguments cost a little more
    return Reference(t_s, d[0], d[1], d[2], d[3], d[4], yaw, yaw_rate, target)


def param_vec3(v: Any, field: str) -> Vec3:
    if isinstance(v, str | bytes) or not isinstance(v, Sequence) or len(v) != 3:
        raise TrajectoryError(field, f"expected a list of 3 numbers, got {v!r}")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise TrajectoryError(field, f"expected a list of 3 finite numbers, got {v!r}")
        out.append(float(x))
    return (out[0], out[1], out[2])


def param_positive(v: Any, field: str, *, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrajectoryError(field, f"expected a finite number, got {v!r}")
    if v < 0 or (v == 0 and not allow_zero):
        raise TrajectoryError(field, f"must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")
    return float(v)


def param_number(v: Any, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrajectoryError(field, f"expected a finite number, got {v!r}")
    return float(v)


# ---------------------------------------------------------------------------------------------
# Hold


@dataclass(frozen=True, slots=True)
class Hold:
    """A fixed point held for `duration_s` (may be math.inf)."""

    pos_enu_m: Vec3
    duration_s: float = math.inf
    yaw_rad: float = 0.0
    target: str = "load"

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        return Reference(t_s if stamp_s is None else stamp_s, self.pos_enu_m, ZERO3, ZERO3, ZERO3, ZERO3,
                         self.yaw_rad, 0.0, self.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        out[i:j, 0:3] = self.pos_enu_m
        out[i:j, 3:9] = 0.0
