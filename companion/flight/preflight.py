"""Pre-flight checks of `companion fly` and `companion simulate` (the same checks, the same
one-line messages), pure functions of the first measured state and the mission: the estimate is
a unit quaternion, the start and the whole planned path (Setup target over the measured load, end
of Raise, the Track trajectory for the load and the UAV above it) lie inside the geofence, and the
thrust curve leaves THRUST_MARGIN over the loaded weight. Warnings (`preflight_warnings`) do not
stop the flight: a mission's explicit Setup target farther than l from the measured load (Setup
flies over the measured load; the mission expected it elsewhere). No I/O."""

from __future__ import annotations

import math

from companion.link.boundary import ThrustMapper
from companion.mission.schema import Mission
from companion.model.state import CargoState, Vec3

THRUST_MARGIN = 1.2  # max thrust must be ≥ 1.2 × the loaded weight
FAILED = "pre-flight check failed: "


def preflight_message(problems: list[str]) -> str:
    """The one line both `fly` and `simulate` refuse a mission with."""
    return FAILED + "; ".join(problems)


def preflight_warnings(state: CargoState, mission: Mission) -> list[str]:
    """What the operator should know before arming, but does not stop the flight."""
    out: list[str] = []
    target = mission.phases.setup.target_enu_m
    l = mission.params.cable_length_m
    load = state.load_pos_enu_m
    if target is not None and math.dist(target, load) > l + 1e-6:
        out.append(
            f"phases.setup.target_enu_m ({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f}) is "
            f"{math.dist(target, load):.2f} m from the measured load at ({load[0]:.2f}, {load[1]:.2f}, "
            f"{load[2]:.2f}), farther than the cable length {l:g} m: Setup flies over the measured load"
        )
    return out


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
    # the mode machine aims Setup one cable length above the measured load (companion.flight.modes)
    pts.append(("setup target", above_load(l)))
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
