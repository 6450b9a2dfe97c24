"""Pre-flight checks of `companion fly`, pure functions of the first measured state and the
mission: the estimate is a unit quaternion, the start and the whole planned path (Setup target,
end of Raise, the Track trajectory for the load and the UAV above it) lie inside the geofence,
and the thrust curve leaves THRUST_MARGIN over the loaded weight. No I/O."""

from __future__ import annotations

import math

from companion.link.boundary import ThrustMapper
from companion.mission.schema import Mission
from companion.model.state import CargoState, Vec3

THRUST_MARGIN = 1.2  # max thrust must be ≥ 1.2 × the loaded weight


def preflight_problems(state: CargoState, mission: Mission, mapper: ThrustMapper) -> tuple[list[str], int]:
    """What stops the flight before arming (one phrase each; empty: go), and how many path
    points were checked against the geofence."""
    problems: list[str] = []
    q = state.uav_quat_wxyz
    if abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-3:
        problems.append("attitude estimate not a unit quaternion")
    fence = mission.limits.geofence
    for who, p in (("UAV", state.uav_pos_enu_m), ("load", state.load_pos_enu_m)):
        if not fence.contains(p):
            problems.append(f"{who} start {p} outside the geofence")
    path = mission_waypoints(mission, state.load_pos_enu_m)
    outside = [(who, p) for who, p in path if not fence.contains(p)]
    if outside:
        who, p = outside[0]
        problems.append(
            f"mission {who} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m ENU outside the geofence "
            f"{fence.min_enu_m}..{fence.max_enu_m} ({len(outside)} of {len(path)} points)"
        )
    pm = mission.params
    need = THRUST_MARGIN * (pm.m_v_kg + pm.m_l_kg) * pm.g_m_s2
    if mapper.max_thrust_n < need:
        problems.append(
            f"thrust margin: max {mapper.max_thrust_n:.1f} N < {THRUST_MARGIN} x loaded weight {need:.1f} N"
        )
    return problems, len(path)


def mission_waypoints(
    mission: Mission, load_start_enu_m: Vec3 | None = None, cable_length_m: float | None = None
) -> list[tuple[str, Vec3]]:
    """The planned path to check against the geofence before take-off: the Setup target, the
    end of Raise and the Track trajectory sampled every 0.1 s (load, and the UAV one cable length
    above it), built with companion.flight.trajectories the way the mode machine builds them."""
    from companion.flight.trajectories import make_trajectory

    l = mission.params.cable_length_m if cable_length_m is None else cable_length_m
    load0 = load_start_enu_m or mission.scenario.load_pos_enu_m
    ph = mission.phases

    def above_load(dz: float) -> Vec3:
        return (load0[0], load0[1], load0[2] + dz)

    pts: list[tuple[str, Vec3]] = []
    setup = ph.setup.target_enu_m
    pts.append(("setup target", setup if setup is not None else above_load(l)))
    rp = ph.raise_
    h = 2.0 * rp.v_peak_m_s * rp.duration_s / math.pi if rp.profile == "literal" else rp.height_m
    raise_end = above_load(h)
    pts.append(("raise end (load)", raise_end))
    traj = make_trajectory(ph.track.trajectory, ph.track.params, raise_end, 0.0, "load")
    n = max(2, int(traj.duration_s / 0.1) + 1)
    for i in range(n):
        p = traj.sample(i * traj.duration_s / (n - 1)).pos_enu_m
        pts.append(("track (load)", (p[0], p[1], p[2])))
        pts.append(("track (UAV)", (p[0], p[1], p[2] + l)))
    return pts
