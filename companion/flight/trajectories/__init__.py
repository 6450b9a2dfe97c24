"""Reference trajectories: pure functions of time giving a `companion.model.state.Reference`.

Every trajectory here is a `Trajectory`: `sample(t_s)` takes the time since the trajectory
began (local time) and returns position, velocity, acceleration, jerk and snap — all
analytic, never differenced — plus a yaw and yaw rate. Before 0 it returns its start point,
after `duration_s` its end point, both at rest (all derivatives zero). `sample(t_s, stamp_s)`
gives the sample `Reference.t_s = stamp_s` instead: the mode machine stamps it on its own clock
without building the Reference twice.

Contents:
- `Hold`: a fixed point.
- `PaperRaise`: Table I's Raise phase, literal (ż = 0.5 sin(πt/3) for 3 s, climbs 3/π ≈ 0.955 m)
  or faithful (z = (H/2)(1 − cos(πt/T)), ends at H at rest). Both start and end with an
  acceleration step (the cosine's acceleration is (H/2)(π/T)² at t = 0 and −(H/2)(π/T)² at T).
- `PaperTrack`: Table I's Track phase read as velocities (NOTES.md point 4): ẋ = sin(πt/6),
  ẏ = 0.5 sin(πt/6), ż = max(0, 0.5 sin(πt/3)) for 6 s, integrated analytically from the start
  point. Honest kinks: acceleration steps at t = 0 (ẍ, ÿ jump to π/6, π/12; z̈ to π/6) and at
  t = 6 (ẍ, ÿ jump back from −π/6, −π/12), and ż has a corner at t = 3 (z̈ jumps from −π/6 to 0).
  With `blend_s` = τ > 0 it is a different, smoothed trajectory: the profile convolved with a
  jerk-limited kernel over τ (same end point, τ longer, no steps; see `PaperTrack`).
- `Waypoints`: rest-to-rest segments through a list of points, minimum-jerk (quintic; jerk
  steps at each join) or minimum-snap (septic; velocity, acceleration and jerk zero at each
  join, snap steps), durations given or computed from a peak speed.
- `PathTrajectory` with `circle_path` / `lemniscate_path` (Gerono: x = a sin θ,
  y = (a/2) sin 2θ): a closed curve traversed with a phase θ(t) that ramps from rest to a
  constant rate and back with a C³ (septic smoothstep) rate profile, so the trajectory starts
  and ends at rest and its snap is continuous. Derivatives by Faà di Bruno's formula from the
  curve's analytic θ-derivatives.
- `YawBlend` / `blend_yaw_from(traj, yaw)`: a trajectory whose yaw reference starts at `yaw` and
  blends into its own (min-snap, ≤ 1 rad/s extra), so the yaw never steps between phases.
- `make_trajectory(kind, params, start_pos_enu_m, start_yaw_rad)`: the factory the mission
  loader and the mode machine use; every trajectory starts exactly at `start_pos_enu_m`.

Yaw: "fixed" (the given yaw, default the start yaw) or "tangent" (along the path's tangent,
atan2(ẏ, ẋ) taken from the curve's θ-derivative so it is defined at rest too; yaw rate
analytic). No I/O, no numpy needed: plain floats are faster for single samples.
"""

from __future__ import annotations

from companion.flight.trajectories.base import MIN_JERK_PEAK, MIN_SNAP_PEAK, Hold, Trajectory, TrajectoryError
from companion.flight.trajectories.factory import TRAJECTORY_TYPES, YawBlend, blend_yaw_from, make_trajectory
from companion.flight.trajectories.paper import PaperRaise, PaperTrack
from companion.flight.trajectories.paper import warm_up as _warm_up_paper
from companion.flight.trajectories.paths import PathTrajectory, circle_path, lemniscate_path
from companion.flight.trajectories.waypoints import Waypoints


def warm_up() -> None:
    """Compile (or load from numba's cache) the compiled profiles: Track's, the blends', and
    their preview-window fills."""
    import numpy as np

    _warm_up_paper()
    for kind in ("min_snap", "min_jerk"):
        wp = Waypoints((0.0, 0.0, 0.0), ((1.0, 0.0, 0.0),), (1.0,), kind)
        wp.sample(0.5)
        wp.fill_pva(0.5, np.zeros(2), 0, 2, 0.0, np.empty((2, 9)))


__all__ = [
    "MIN_JERK_PEAK",
    "MIN_SNAP_PEAK",
    "TRAJECTORY_TYPES",
    "Hold",
    "PaperRaise",
    "PaperTrack",
    "PathTrajectory",
    "Trajectory",
    "TrajectoryError",
    "Waypoints",
    "YawBlend",
    "blend_yaw_from",
    "circle_path",
    "lemniscate_path",
    "make_trajectory",
    "warm_up",
]
