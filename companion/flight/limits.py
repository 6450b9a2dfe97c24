"""The flight envelope, checked once per control step for `fly` and `simulate` alike.

`limit_exceeded(state, limits, load_hangs=...)` names the first limit the measured state
breaks, or None: tilt of the UAV, speed of the UAV or the load, either of them outside the
geofence, and — only while the load hangs from the cable (`load_hangs`; the cable starts slack
and sideways, and in Pull it still slants to the load on the ground) — the cable's swing from
vertical. The mode machine acts on it with its one recovery policy (Hover →
SetDown if the load hangs → Release → Land; companion.flight.modes); the app's own failsafes
(companion.app.failsafe) cover only what the mode machine cannot see (stale telemetry, a lost
mode, an interrupt).

Pure core: no I/O, no printing.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from companion.model.state import CargoState, QuatWXYZ, Vec3
from companion.model.vec3 import norm3, sub3

if TYPE_CHECKING:
    from companion.mission.schema import Geofence, Limits

def tilt_deg(quat_wxyz: QuatWXYZ) -> float:
    """Angle between body z (FLU) and inertial up (ENU) for a unit quaternion body → inertial."""
    _, x, y, _ = quat_wxyz
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))


def swing_deg(uav_pos_enu_m: Vec3, load_pos_enu_m: Vec3) -> float:
    """Angle between the cable (load → UAV) and up; 0 for coincident points."""
    d = sub3(uav_pos_enu_m, load_pos_enu_m)
    n = norm3(d)
    return math.degrees(math.acos(max(-1.0, min(1.0, d[2] / n)))) if n > 1e-9 else 0.0


def _fmt(p: Vec3) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"


def _left_fence(who: str, p: Vec3, fence: Geofence) -> str:
    return f"{who} at {_fmt(p)} m ENU left the geofence {fence.min_enu_m}..{fence.max_enu_m}"


def limit_exceeded(state: CargoState, limits: Limits, *, load_hangs: bool) -> str | None:
    """The first limit `state` breaks (one line saying by how much), or None."""
    return Envelope(limits).exceeded(state, load_hangs=load_hangs)


# how far inside a limit a squared speed or a cosine must be for the exact test to be skipped:
# far above the rounding of sqrt/acos/degrees, far below anything a limit could mean
_MARGIN = 1e-9


class Envelope:
    """`limits` checked once per control step. `exceeded` decides exactly as the plain tests
    (tilt_deg(q) > tilt_max_deg, |v| > speed_max_m_s, the geofence, swing_deg > swing_max_deg)
    but skips the acos/sqrt of a test whose cheap form (squared speed, cosine) is clearly inside
    the limit: the step that breaks a limit computes, and reports, the same number."""

    __slots__ = ("_cos_swing_ok", "_cos_tilt_ok", "_fence", "_speed2_ok", "limits")

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        # (a limit ≤ 0 never skips: cos 0 + margin > 1, and a squared speed is ≥ 0)
        self._cos_tilt_ok = math.cos(math.radians(min(max(limits.tilt_max_deg, 0.0), 180.0))) + _MARGIN
        self._cos_swing_ok = math.cos(math.radians(min(max(limits.swing_max_deg, 0.0), 180.0))) + _MARGIN
        vmax = max(limits.speed_max_m_s, 0.0)
        self._speed2_ok = vmax * vmax * (1.0 - _MARGIN)
        lo, hi = limits.geofence.min_enu_m, limits.geofence.max_enu_m
        self._fence = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])

    @property
    def cheap_bounds(self) -> tuple[float, float, tuple[float, ...], float]:
        """(cos tilt, squared speed, geofence x0, x1, y0, y1, z0, z1, cos swing): the bounds
        `exceeded` skips the exact tests within (a compiled caller stops short of any of them)."""
        return self._cos_tilt_ok, self._speed2_ok, self._fence, self._cos_swing_ok

    def exceeded(self, state: CargoState, *, load_hangs: bool) -> str | None:
        # unrolled over UAV and load on unpacked floats (no per-step tuples of pairs, no calls
        # while every limit holds): this runs at the control rate
        lim = self.limits
        _, x, y, _ = state.uav_quat_wxyz
        if 1.0 - 2.0 * (x * x + y * y) < self._cos_tilt_ok:  # the cosine of tilt_deg(q)
            tilt = tilt_deg(state.uav_quat_wxyz)
            if tilt > lim.tilt_max_deg:
                return f"tilt {tilt:.1f}° > limit {lim.tilt_max_deg:g}°"
        speed2_ok = self._speed2_ok
        vx, vy, vz = state.uav_vel_enu_m_s
        s2 = vx * vx + vy * vy + vz * vz
        if s2 >= speed2_ok and math.sqrt(s2) > lim.speed_max_m_s:  # math.sqrt(s2) is norm3(v)
            return f"UAV speed {math.sqrt(s2):.2f} m/s > limit {lim.speed_max_m_s:g} m/s"
        vx, vy, vz = state.load_vel_enu_m_s
        s2 = vx * vx + vy * vy + vz * vz
        if s2 >= speed2_ok and math.sqrt(s2) > lim.speed_max_m_s:
            return f"load speed {math.sqrt(s2):.2f} m/s > limit {lim.speed_max_m_s:g} m/s"
        # Geofence.contains, on the bounds taken once
        x0, x1, y0, y1, z0, z1 = self._fence
        ux, uy, uz = pu = state.uav_pos_enu_m
        lx, ly, lz = pl = state.load_pos_enu_m
        if not (x0 <= ux <= x1 and y0 <= uy <= y1 and z0 <= uz <= z1):
            return _left_fence("UAV", pu, lim.geofence)
        if not (x0 <= lx <= x1 and y0 <= ly <= y1 and z0 <= lz <= z1):
            return _left_fence("load", pl, lim.geofence)
        if load_hangs:
            dx, dy, dz = ux - lx, uy - ly, uz - lz
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            if not (n > 1e-9 and dz / n >= self._cos_swing_ok):  # the cosine of swing_deg
                swing = swing_deg(pu, pl)
                if swing > lim.swing_max_deg:
                    return f"swing {swing:.1f}° > limit {lim.swing_max_deg:g}°"
        return None
