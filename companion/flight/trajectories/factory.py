"""`make_trajectory` (the one factory the mission loader and the mode machine use) and the
yaw blend that joins phases (`YawBlend`, `blend_yaw_from`). Pure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from companion.flight.trajectories.base import (
    MIN_SNAP_PEAK,
    Derivs,
    Hold,
    Trajectory,
    TrajectoryError,
    Window,
    add3,
    param_number,
    param_positive,
    param_vec3,
)
from companion.flight.trajectories.paper import PaperTrack
from companion.flight.trajectories.paths import PathFn, PathTrajectory, circle_path, lemniscate_path
from companion.flight.trajectories.waypoints import _BLENDS, Waypoints, min_snap_profile
from companion.model.state import Reference, Vec3

# ---------------------------------------------------------------------------------------------
# Yaw blending


@dataclass(frozen=True, slots=True)
class YawBlend:
    """`inner` with its yaw reference blended in from `inner`'s start yaw + `delta_rad`: the yaw
    offset decays from delta_rad to 0 over `blend_s` with a min-snap profile, so a trajectory whose
    own yaw starts elsewhere (yaw_mode tangent) joins the previous yaw without a step."""

    inner: Trajectory
    delta_rad: float
    blend_s: float

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        r = self.inner.sample(t_s, stamp_s)
        if t_s >= self.blend_s:
            return r
        u = max(0.0, t_s / self.blend_s)
        s0, s1, _, _, _ = min_snap_profile(u)
        return Reference(r.t_s, r.pos_enu_m, r.vel_enu_m_s, r.acc_enu_m_s2, r.jerk_enu_m_s3, r.snap_enu_m_s4,
                         r.yaw_rad + self.delta_rad * (1.0 - s0),
                         r.yaw_rate_rad_s - self.delta_rad * s1 / self.blend_s, r.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        self.inner.fill_pva(t_s, offsets_s, i, j, t0_s, out)  # the blend changes the yaw only


def blend_yaw_from(traj: Trajectory, yaw_rad: float, max_rate_rad_s: float = 1.0) -> Trajectory:
    """`traj` starting at yaw `yaw_rad` (wrapped to the shorter way) and blending into its own yaw,
    with a peak extra yaw rate of `max_rate_rad_s` (blend at least 0.5 s); `traj` itself when its
    yaw already starts there."""
    delta = math.remainder(yaw_rad - traj.sample(0.0).yaw_rad, 2.0 * math.pi)
    if abs(delta) < 1e-9:
        return traj
    return YawBlend(traj, delta, max(0.5, MIN_SNAP_PEAK * abs(delta) / max_rate_rad_s))


# ---------------------------------------------------------------------------------------------
# Factory

TRAJECTORY_TYPES: dict[str, frozenset[str]] = {
    "paper_table1": frozenset({"duration_s", "v_peak_m_s", "blend_s"}),
    "hold": frozenset({"duration_s"}),
    "waypoints": frozenset(
        {"points_enu_m", "relative", "kind", "speed_m_s", "durations_s", "dwell_s", "yaw_mode"}
    ),
    "circle": frozenset({"radius_m", "period_s", "turns", "ramp_s", "heading_deg", "yaw_mode"}),
    "lemniscate": frozenset({"half_width_m", "period_s", "turns", "ramp_s", "heading_deg", "yaw_mode"}),
}


def _rotate_path(path: PathFn, heading_rad: float) -> PathFn:
    if heading_rad == 0.0:
        return path
    c, s = math.cos(heading_rad), math.sin(heading_rad)

    def rot(v: Vec3) -> Vec3:
        return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

    def f(th: float) -> Derivs:
        p0, p1, p2, p3, p4 = path(th)
        return (rot(p0), rot(p1), rot(p2), rot(p3), rot(p4))

    return f


def make_trajectory(
    kind: str,
    params: Mapping[str, Any],
    start_pos_enu_m: Vec3,
    start_yaw_rad: float = 0.0,
    target: str = "load",
) -> Trajectory:
    """Build a trajectory of `kind` starting exactly at `start_pos_enu_m`.

    Raises `TrajectoryError(field, message)` for unknown kinds, unknown or invalid parameters.
    Parameters (all optional unless said):
    - paper_table1: duration_s (6), v_peak_m_s ([1, 0.5, 0.5]), blend_s (0 = Table I literally;
      τ > 0, up to duration_s/2: the profile blended with the jerk-limited kernel, NOT the same
      trajectory, see PaperTrack).
    - hold: duration_s (5).
    - waypoints: points_enu_m (required, list of [x, y, z]), relative (false: absolute ENU;
      true: offsets from the start), kind (min_snap | min_jerk), speed_m_s (0.5, peak speed) or
      durations_s (one per point), dwell_s (0), yaw_mode (fixed | segment).
    - circle: radius_m (1), period_s (8), turns (1), ramp_s (2), heading_deg (0: centre at
      start + (−r, 0, 0), leaving the start heading +y, counter-clockwise seen from above; the
      whole figure rotated about the start by heading_deg), yaw_mode (fixed | tangent).
    - lemniscate: half_width_m (1), period_s (12), turns (1), ramp_s (2), heading_deg (0),
      yaw_mode (fixed | tangent).
    """
    if not isinstance(kind, str) or kind not in TRAJECTORY_TYPES:
        raise TrajectoryError(
            "type", f"unknown trajectory type {kind!r}; expected one of {', '.join(sorted(TRAJECTORY_TYPES))}"
        )
    for key in params:
        if key not in TRAJECTORY_TYPES[kind]:
            raise TrajectoryError(
                str(key),
                f"unknown parameter for {kind} (allowed: {', '.join(sorted(TRAJECTORY_TYPES[kind]))})",
            )
    p0 = start_pos_enu_m
    if kind == "paper_table1":
        return PaperTrack(
            p0,
            param_positive(params.get("duration_s", 6.0), "duration_s"),
            param_vec3(params.get("v_peak_m_s", [1.0, 0.5, 0.5]), "v_peak_m_s"),
            start_yaw_rad,
            target,
            param_positive(params.get("blend_s", 0.0), "blend_s", allow_zero=True),
        )
    if kind == "hold":
        return Hold(
            p0,
            param_positive(params.get("duration_s", 5.0), "duration_s", allow_zero=True),
            start_yaw_rad,
            target,
        )
    if kind == "waypoints":
        if "points_enu_m" not in params:
            raise TrajectoryError("points_enu_m", "required for waypoints")
        raw = params["points_enu_m"]
        if isinstance(raw, str | bytes) or not isinstance(raw, Sequence) or not raw:
            raise TrajectoryError("points_enu_m", "expected a non-empty list of [x, y, z] points")
        pts = [param_vec3(p, f"points_enu_m[{i}]") for i, p in enumerate(raw)]
        relative = params.get("relative", False)
        if not isinstance(relative, bool):
            raise TrajectoryError("relative", f"expected true or false, got {relative!r}")
        if relative:
            pts = [add3(p0, p) for p in pts]
        blend = params.get("kind", "min_snap")
        if not isinstance(blend, str) or blend not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {', '.join(sorted(_BLENDS))}, got {blend!r}")
        dwell = param_positive(params.get("dwell_s", 0.0), "dwell_s", allow_zero=True)
        yaw_mode = params.get("yaw_mode", "fixed")
        if not isinstance(yaw_mode, str) or yaw_mode not in ("fixed", "segment"):
            raise TrajectoryError("yaw_mode", f"must be fixed or segment, got {yaw_mode!r}")
        if "durations_s" in params:
            if "speed_m_s" in params:
                raise TrajectoryError("durations_s", "give either durations_s or speed_m_s, not both")
            raw_d = params["durations_s"]
            if isinstance(raw_d, str | bytes) or not isinstance(raw_d, Sequence) or len(raw_d) != len(pts):
                raise TrajectoryError("durations_s", f"expected {len(pts)} durations, one per point")
            durs = tuple(param_positive(d, f"durations_s[{i}]") for i, d in enumerate(raw_d))
            return Waypoints(p0, tuple(pts), durs, blend, dwell, start_yaw_rad, yaw_mode, target)
        speed = param_positive(params.get("speed_m_s", 0.5), "speed_m_s")
        return Waypoints.from_speed(
            p0, pts, speed, blend, dwell_s=dwell, yaw_rad=start_yaw_rad, yaw_mode=yaw_mode, target=target
        )
    # circle / lemniscate
    period = param_positive(params.get("period_s", 8.0 if kind == "circle" else 12.0), "period_s")
    turns = param_positive(params.get("turns", 1.0), "turns")
    ramp = param_positive(params.get("ramp_s", 2.0), "ramp_s", allow_zero=True)
    heading = math.radians(param_number(params.get("heading_deg", 0.0), "heading_deg"))
    yaw_mode = params.get("yaw_mode", "fixed")
    if not isinstance(yaw_mode, str) or yaw_mode not in ("fixed", "tangent"):
        raise TrajectoryError("yaw_mode", f"must be fixed or tangent, got {yaw_mode!r}")
    if kind == "circle":
        path = circle_path(param_positive(params.get("radius_m", 1.0), "radius_m"))
    else:
        path = lemniscate_path(param_positive(params.get("half_width_m", 1.0), "half_width_m"))
    return PathTrajectory(
        p0, _rotate_path(path, heading), period, turns, ramp, start_yaw_rad, yaw_mode, target
    )
