"""Rest-to-rest segments through points, minimum-jerk or minimum-snap (`Waypoints`). Pure."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.flight.trajectories.base import (
    MIN_JERK_PEAK,
    MIN_SNAP_PEAK,
    Derivs,
    TrajectoryError,
    Window,
    put_pva,
)
from companion.jit import jit
from companion.model.state import Reference, Vec3

# ---------------------------------------------------------------------------------------------
# Waypoints

# s(τ) and its τ-derivatives for rest-to-rest blends on τ ∈ [0, 1]


# compiled (numba via companion.jit: a sample per control step); `u ** 4.0` is the C library's pow
# in numba as `u**4` is in CPython (an integer exponent would be unrolled into products)
@jit
def min_jerk_profile(u: float) -> tuple[float, float, float, float, float]:
    u2, u3 = u * u, u * u * u
    return (
        10 * u3 - 15 * u3 * u + 6 * u3 * u2,
        30 * u2 - 60 * u3 + 30 * u2 * u2,
        60 * u - 180 * u2 + 120 * u3,
        60 - 360 * u + 360 * u2,
        -360 + 720 * u,
    )


@jit
def min_snap_profile(u: float) -> tuple[float, float, float, float, float]:
    u2, u3, u4 = u * u, u * u * u, u ** 4.0
    return (
        35 * u4 - 84 * u4 * u + 70 * u4 * u2 - 20 * u4 * u3,
        140 * u3 - 420 * u4 + 420 * u4 * u - 140 * u4 * u2,
        420 * u2 - 1680 * u3 + 2100 * u4 - 840 * u4 * u,
        840 * u - 5040 * u2 + 8400 * u3 - 4200 * u4,
        840 - 10080 * u + 25200 * u2 - 16800 * u3,
    )


# a segment, derived once, as a row of Waypoints' array for the compiled sample: start and end
# point, duration, its square, cube and fourth power (by Python's pow; NaN if they overflow),
# displacement, yaw
_SEG_A, _SEG_B, _SEG_DUR, _SEG_POW, _SEG_DELTA, _SEG_YAW, _SEG_LEN = 0, 3, 6, 7, 10, 13, 14
_Z3 = (0.0, 0.0, 0.0)

_BLENDS: dict[str, tuple[Callable[[float], tuple[float, float, float, float, float]], float]] = {
    "min_jerk": (min_jerk_profile, MIN_JERK_PEAK),
    "min_snap": (min_snap_profile, MIN_SNAP_PEAK),
}


@dataclass(frozen=True, slots=True)
class Waypoints:
    """Rest-to-rest segments start → points[0] → points[1] → …, each a straight blend.

    `kind` is "min_jerk" (quintic) or "min_snap" (septic). `durations_s[i]` is segment i's
    duration; `dwell_s` is an optional rest at each reached point. Yaw: fixed `yaw_rad`, or
    with `yaw_mode="segment"` the direction of each segment (constant within it; it jumps at
    the joins while at rest).
    """

    start_pos_enu_m: Vec3
    points_enu_m: tuple[Vec3, ...]
    durations_s: tuple[float, ...]
    kind: str = "min_snap"
    dwell_s: float = 0.0
    yaw_rad: float = 0.0
    yaw_mode: str = "fixed"
    target: str = "load"
    # derived once (a sample per control step): the segments' rows (_SEG_*), the total duration
    _segments: npt.NDArray[np.float64] = field(init=False, repr=False, compare=False)
    duration_s: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.points_enu_m) != len(self.durations_s) or not self.points_enu_m:
            raise TrajectoryError("durations_s", "need one positive duration per waypoint")
        if self.kind not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {sorted(_BLENDS)}, got {self.kind!r}")
        if any(not d > 0 for d in self.durations_s):
            raise TrajectoryError("durations_s", "every duration must be > 0")
        segs = []
        a = self.start_pos_enu_m
        for i, (b, dur) in enumerate(zip(self.points_enu_m, self.durations_s, strict=True)):
            delta = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
            pw: tuple[float, float, float]
            try:
                pw = (dur**2, dur**3, dur**4)
            except OverflowError:  # an absurd duration: only a sample inside the segment raises
                pw = (math.nan, math.nan, math.nan)
            segs.append((*a, *b, dur, *pw, *delta, self._segment_yaw(i)))
            a = b
        rows = np.array(segs, np.float64)
        assert rows.shape == (len(segs), _SEG_LEN)
        object.__setattr__(self, "_segments", rows)
        object.__setattr__(self, "duration_s", sum(self.durations_s) + self.dwell_s * len(self.durations_s))

    @staticmethod
    def from_speed(
        start_pos_enu_m: Vec3,
        points_enu_m: Sequence[Vec3],
        speed_m_s: float,
        kind: str = "min_snap",
        min_duration_s: float = 0.5,
        **kw: Any,
    ) -> Waypoints:
        """Durations so that each segment's peak speed is `speed_m_s` (not below `min_duration_s`)."""
        if kind not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {sorted(_BLENDS)}, got {kind!r}")
        peak = _BLENDS[kind][1]
        durs = []
        prev = start_pos_enu_m
        for p in points_enu_m:
            dist = math.dist(prev, p)
            durs.append(max(min_duration_s, peak * dist / speed_m_s))
            prev = p
        return Waypoints(start_pos_enu_m, tuple(points_enu_m), tuple(durs), kind, **kw)

    def _segment_yaw(self, i: int) -> float:
        if self.yaw_mode != "segment":
            return self.yaw_rad
        a = self.start_pos_enu_m if i == 0 else self.points_enu_m[i - 1]
        b = self.points_enu_m[i]
        dx, dy = b[0] - a[0], b[1] - a[1]
        if math.hypot(dx, dy) < 1e-9:
            return self.yaw_rad if i == 0 else self._segment_yaw(i - 1)
        return math.atan2(dy, dx)

    @property
    def kernel_numbers(self) -> npt.NDArray[np.float64]:
        """The segments' rows `_waypoints_derivs` takes (what a compiled caller samples with)."""
        return self._segments

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        snap = self.kind == "min_snap"
        ok, (p, v, acc, j, sn), yaw = _waypoints_derivs(t_s, self._segments, self.dwell_s, snap)
        if not ok:
            raise OverflowError(f"a segment's duration of {self.durations_s} s overflows its powers")
        return Reference(t_s if stamp_s is None else stamp_s, p, v, acc, j, sn, yaw, 0.0, self.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        if not _waypoints_pva(t_s, offsets_s, i, j, t0_s, self._segments, self.dwell_s,
                              self.kind == "min_snap", out):
            raise OverflowError(f"a segment's duration of {self.durations_s} s overflows its powers")


@jit
def _waypoints_pva(t_s: float, offs: Window, i: int, j: int, t0_s: float, k: npt.NDArray[np.float64],
                   dwell_s: float, snap: bool, out: Window) -> bool:
    """`Waypoints.fill_pva`'s rows from `_waypoints_derivs`; False where `sample` would raise."""
    for n in range(i, j):
        x = (t_s + offs[n]) - t0_s
        ok, d, _ = _waypoints_derivs(x if x > 0.0 else 0.0, k, dwell_s, snap)  # max(0.0, x)
        if not ok:
            return False
        put_pva(out, n, d)
    return True


@jit
def _waypoints_derivs(t_s: float, k: npt.NDArray[np.float64], dwell_s: float,
                      snap: bool) -> tuple[bool, Derivs, float]:
    """(ok, position and derivatives, yaw) of the segments `k` (rows _SEG_*) at local time t_s;
    ok False inside a segment whose duration's powers overflow."""
    if t_s <= 0.0:
        return _at_rest(k, 0, _SEG_A)
    t = t_s
    n = k.shape[0]
    for i in range(n):
        dur = float(k[i, _SEG_DUR])
        if t < dur:
            s0, s1, s2, s3, s4 = min_snap_profile(t / dur) if snap else min_jerk_profile(t / dur)
            c = _SEG_POW
            dur2, dur3, dur4 = float(k[i, c]), float(k[i, c + 1]), float(k[i, c + 2])
            if math.isnan(dur2):
                return False, (_Z3, _Z3, _Z3, _Z3, _Z3), 0.0
            # a + s·δ and (s^(k) / dur^k)·δ, unrolled
            k1, k2, k3, k4 = s1 / dur, s2 / dur2, s3 / dur3, s4 / dur4
            c = _SEG_A
            ax, ay, az = float(k[i, c]), float(k[i, c + 1]), float(k[i, c + 2])
            c = _SEG_DELTA
            dx, dy, dz = float(k[i, c]), float(k[i, c + 1]), float(k[i, c + 2])
            return True, (
                (ax + s0 * dx, ay + s0 * dy, az + s0 * dz),
                (k1 * dx, k1 * dy, k1 * dz),
                (k2 * dx, k2 * dy, k2 * dz),
                (k3 * dx, k3 * dy, k3 * dz),
                (k4 * dx, k4 * dy, k4 * dz),
            ), float(k[i, _SEG_YAW])
        t -= dur
        if t < dwell_s:
            return _at_rest(k, i, _SEG_B)
        t -= dwell_s
    return _at_rest(k, n - 1, _SEG_B)


@jit
def _at_rest(k: npt.NDArray[np.float64], i: int, c: int) -> tuple[bool, Derivs, float]:
    """At rest at the point in columns c..c+2 of segment i, with its yaw."""
    p = (float(k[i, c]), float(k[i, c + 1]), float(k[i, c + 2]))
    return True, (p, _Z3, _Z3, _Z3, _Z3), float(k[i, _SEG_YAW])
