"""Entering a mode: `_enter` (the transition record, the controller, the guards reset, the plan
published) and one `_to_*` per mode, each building the mode's reference from where the previous
one ended. Part of `companion.flight.modes.ModeMachine`."""

from __future__ import annotations

import math

from companion.flight.guards import DwellGuard, up_by, yaw_of
from companion.flight.mode_plan import ModePlan
from companion.flight.mode_state import (
    DONE,
    HOLD,
    HOVER,
    LAND,
    LOWER,
    PULL,
    RAISE,
    RELEASE,
    SETDOWN,
    SETUP,
    TAUT_MODES,
    TRACK,
    Transition,
)
from companion.flight.trajectories import (
    MIN_SNAP_PEAK,
    Hold,
    PaperRaise,
    Trajectory,
    Waypoints,
    blend_yaw_from,
    make_trajectory,
)
from companion.model.state import CargoState, Vec3


class ModeEntries(ModePlan):
    """Entering each mode (see the module docstring)."""

    def _enter(self, t: float, mode: str, traj: Trajectory, reason: str, *, abort: bool = False) -> None:
        planned = self._next
        self._next = None
        prev = (self._t_enter, self._traj) if self.transitions else None
        if planned is not None and planned[0] == mode and planned[1] <= t + 1e-6 and not abort:
            # the phase the preview has been shown: enter it as planned (the same trajectory,
            # from its planned start, at most one control step ago)
            t_start, traj_in = planned[1], planned[2]
        else:
            t_start = t
            # a trajectory whose own yaw starts elsewhere (tangent yaw) joins the current yaw smoothly
            traj_in = blend_yaw_from(traj, self._yaw) if self.transitions else traj
        self.transitions.append(Transition(t, self._mode, mode, reason))
        controller = self.controllers.load if mode in TAUT_MODES else self.controllers.pose
        if controller is not self._controller:
            controller.reset()
        self._controller = controller
        self._mode = mode
        self._t_enter = t_start
        self._traj = traj_in
        self._guard = DwellGuard(self._dwell_for(mode))
        self._slack.reset()
        self._sink.reset()
        self._track_err.reset()
        self._fl_pos.reset()
        self._fl_vel.reset()
        self._weight_off_t = None
        self._reason = reason
        if abort:
            self._aborted = True
            if self._abort_cause is None:
                self._abort_cause = reason
        self._update_plan(prev)

    def _dwell_for(self, mode: str) -> float:
        ph = self.mission.phases
        return {
            SETUP: ph.setup.dwell_s,
            PULL: ph.pull.dwell_s,
            RAISE: ph.raise_.dwell_s,
            TRACK: ph.track.dwell_s,
            LOWER: ph.lower.dwell_s if ph.lower is not None else 0.0,
            SETDOWN: ph.set_down.dwell_s,
            LAND: ph.land.dwell_s,
        }.get(mode, 0.0)

    # ----------------------------------------------------------------------------------------
    # entering modes (each builds the mode's reference from where the previous one ended)

    def _start(self, s: CargoState) -> None:
        m = self.mission
        ph = m.phases
        self._load_ground_z = s.load_pos_enu_m[2]
        self._uav_ground_z = (
            ph.land.touchdown_z_m if ph.land.touchdown_z_m is not None else s.uav_pos_enu_m[2]
        )
        self._yaw = (
            math.radians(ph.setup.yaw_deg) if ph.setup.yaw_deg is not None else yaw_of(s.uav_quat_wxyz)
        )
        # always one cable length above the MEASURED load: the one place where the cable is
        # straight and vertical without pulling the load sideways (a target elsewhere drags it)
        target = up_by(s.load_pos_enu_m, self._l)
        mission_target = ph.setup.target_enu_m
        note = ""
        if mission_target is not None and math.dist(mission_target, target) > 1e-3:
            away = math.dist(mission_target, target)
            note = f" (the mission's target {_fmt(mission_target)} is {away:.2f} m away)"
        self._setup_target = target
        self._setup_load = s.load_pos_enu_m
        if ph.setup.profile == "step":
            traj: Trajectory = Hold(target, 0.0, self._yaw, "uav")
        else:
            traj = Waypoints(
                s.uav_pos_enu_m, (target,), (ph.setup.duration_s,), "min_snap", 0.0, self._yaw, "fixed", "uav"
            )
        self._enter(
            s.t_s, SETUP, traj, f"start: fly to {_fmt(target)} above the measured load, cable slack{note}"
        )

    def _to_setup_again(self, s: CargoState, reason: str) -> None:
        """Back from Pull to Setup: fly from where the UAV is to one cable length above where the
        load now lies (it may have been dragged), at the landing speed."""
        self._pull_retries += 1
        target = up_by(s.load_pos_enu_m, self._l)
        self._setup_target = target
        self._setup_load = s.load_pos_enu_m
        speed = self.mission.phases.land.speed_m_s
        traj = Waypoints.from_speed(
            s.uav_pos_enu_m, [target], speed, "min_snap", min_duration_s=1.0, yaw_rad=self._yaw, target="uav"
        )
        self._enter(s.t_s, SETUP, traj, reason)

    def _retarget_setup(self, s: CargoState, shift: Vec3) -> None:
        """The load moved during Setup (pushed, or dragged by a disturbance): aim one cable length
        above where it lies now — not the old target shifted by the drag, which pulled it on by as
        much again — from where the reference is now, at the landing speed. Not a mode change (no
        transition); the move's end restarts the timeout and the guard."""
        self._retargets += 1
        del shift
        target = up_by(s.load_pos_enu_m, self._l)
        self._setup_target = target
        self._setup_load = s.load_pos_enu_m
        speed = self.mission.phases.land.speed_m_s
        start = self._ref_now(s.t_s).pos_enu_m
        self._traj = Waypoints.from_speed(
            start, [target], speed, "min_snap", min_duration_s=1.0, yaw_rad=self._yaw, target="uav"
        )
        self._t_enter = s.t_s
        self._guard.reset()
        self._fl_pos.reset()
        self._fl_vel.reset()

    def _to_pull(self, s: CargoState, reason: str) -> None:
        self._enter(s.t_s, PULL, Hold(s.load_pos_enu_m, 0.0, self._yaw, "load"), reason)

    def _to_raise(self, s: CargoState, reason: str) -> None:
        rp = self.mission.phases.raise_
        start = self._ref_now(s.t_s).pos_enu_m
        if rp.profile == "literal":
            traj = PaperRaise.literal(start, rp.v_peak_m_s, rp.duration_s, self._yaw)
        else:
            traj = PaperRaise.cosine(start, rp.height_m, rp.duration_s, self._yaw)
        self._load_max_z = s.load_pos_enu_m[2]
        self._enter(s.t_s, RAISE, traj, reason)

    def _to_track(self, s: CargoState, reason: str) -> None:
        tp = self.mission.phases.track
        start = self._ref_end().pos_enu_m
        traj = make_trajectory(tp.trajectory, tp.params, start, self._yaw, "load")
        self._enter(s.t_s, TRACK, traj, reason)

    def _to_hold(self, s: CargoState, reason: str) -> None:
        end = self._ref_end()
        self._yaw = end.yaw_rad
        hp = self.mission.phases.hold
        self._enter(s.t_s, HOLD, Hold(end.pos_enu_m, hp.duration_s, self._yaw, "load"), reason)

    def _to_lower(self, s: CargoState, reason: str) -> None:
        lp = self.mission.phases.lower
        assert lp is not None  # Lower is entered only on a delivery mission
        self._enter(s.t_s, LOWER, self._lower_traj(self._ref_end().pos_enu_m, self._yaw), reason)

    def _to_set_down(self, s: CargoState, reason: str, *, abort: bool = False) -> None:
        ph = self.mission.phases
        sp = ph.set_down
        # normally from the (load) reference + l e3; after an abort from where the UAV is
        start = s.uav_pos_enu_m if abort else self._uav_ref_pos(s.t_s)
        goal = (start[0], start[1], self._load_ground_z + self._l - sp.slack_m)
        if goal[2] >= start[2]:
            goal = (start[0], start[1], start[2] - sp.slack_m)
        # from high up (an abort), first descend at the landing speed until the load is a
        # little above the ground, then at the set-down speed
        near_z = self._load_ground_z + self._l + (ph.lower.height_m if ph.lower is not None else 0.05)
        if start[2] > near_z + 0.05:
            near = (start[0], start[1], near_z)
            durs = (
                max(0.5, MIN_SNAP_PEAK * (start[2] - near_z) / ph.land.speed_m_s),
                max(0.5, MIN_SNAP_PEAK * (near_z - goal[2]) / sp.speed_m_s),
            )
            traj: Trajectory = Waypoints(
                start, (near, goal), durs, "min_snap", 0.0, self._yaw, "fixed", "uav"
            )
        else:
            traj = Waypoints.from_speed(
                start, [goal], sp.speed_m_s, "min_snap", yaw_rad=self._yaw, target="uav"
            )
        self._enter(s.t_s, SETDOWN, traj, reason, abort=abort)

    def _to_release(self, s: CargoState, reason: str) -> None:
        rp = self.mission.phases.release
        self._enter(s.t_s, RELEASE, Hold(self._uav_ref_pos(s.t_s), rp.duration_s, self._yaw, "uav"), reason)

    def _to_land(self, s: CargoState, reason: str, *, abort: bool = False) -> None:
        lp = self.mission.phases.land
        start = self._uav_ref_pos(s.t_s)
        off = lp.offset_enu_m if lp.offset_enu_m is not None else (0.5 * self._l, 0.0, 0.0)
        load = s.load_pos_enu_m
        goal = (load[0] + off[0], load[1] + off[1], self._uav_ground_z + off[2])
        traj = Waypoints.from_speed(start, [goal], lp.speed_m_s, "min_snap", yaw_rad=self._yaw, target="uav")
        self._enter(s.t_s, LAND, traj, reason, abort=abort)

    def _to_hover(self, s: CargoState, reason: str) -> None:
        hover_s = self.mission.failsafes.hover_s
        self._enter(s.t_s, HOVER, Hold(s.uav_pos_enu_m, hover_s, self._yaw, "uav"), reason, abort=True)
        self._abort_path = True

    def _to_done(self, s: CargoState, reason: str, *, abort: bool = False) -> None:
        self._landed = self._mode == LAND
        end = self._ref_now(s.t_s)
        self._enter(s.t_s, DONE, Hold(end.pos_enu_m, math.inf, self._yaw, end.target), reason, abort=abort)
        # Done keeps the last controller (holding the load, or idle on the ground)
        if end.target == "load":
            self._controller = self.controllers.load


def _fmt(p: Vec3) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
