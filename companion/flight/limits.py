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
    tilt = tilt_deg(state.uav_quat_wxyz)
    if tilt > limits.tilt_max_deg:
        return f"tilt {tilt:.1f}° > limit {limits.tilt_max_deg:g}°"
    # unrolled over UAV and load (no per-step tuples of pairs): this runs at the control rate
    vmax = limits.speed_max_m_s
    speed = norm3(state.uav_vel_enu_m_s)
    if speed > vmax:
        return f"UAV speed {speed:.2f} m/s > limit {vmax:g} m/s"
    speed = norm3(state.load_vel_enu_m_s)
    if speed > vmax:
        return f"load speed {speed:.2f} m/s > limit {vmax:g} m/s"
    fence = limits.geofence
    if not fence.contains(state.uav_pos_enu_m):
        return _left_fence("UAV", state.uav_pos_enu_m, fence)
    if not fence.contains(state.load_pos_enu_m):
        return _left_fence("load", state.load_pos_enu_m, fence)
    if load_hangs:
        swing = swing_deg(state.uav_pos_enu_m, state.load_pos_enu_m)
        if swing > limits.swing_max_deg:
            return f"swing {swing:.1f}° > limit {limits.swing_max_deg:g}°"
    return None
