"""The lift-and-carry mode machine: Setup → Pull → Raise → Track → Hold, then (delivery missions)
Lower → SetDown → Release → Land → Done.

Each control step, `ModeMachine.step(state)` checks the current mode's guards on the *measured*
state, switches mode if one fires, samples the mode's reference and asks the mode's controller
for a command. Pure core: no I/O, no clock of its own (time is `CargoState.t_s`), no printing;
transitions are kept as data in `ModeMachine.transitions`.

Controllers: Setup, SetDown, Release, Land and Hover fly the UAV alone (`controllers.pose`,
reference target "uav"); Pull, Raise, Track, Hold and Lower fly the load through the taut cable
(`controllers.load`, target "load").

Guards (NOTES.md point 5) use tolerances with hysteresis and a dwell: a guard starts its timer
when its condition holds at the tolerance, keeps it while the condition holds at HYSTERESIS ×
the tolerance, and fires after the dwell — so measurement noise near a threshold neither fires a
guard early nor resets it every other sample.

The Setup → Pull guard is judged on what the Pull needs, from measured states: the cable straight
within a tolerance relative to l (the plant's l is itself uncertain), the cable within
swing_tol_deg of vertical (the UAV over the load, wherever the load now lies), and the UAV near its
target, slow, level and calm. The position and speed tolerances widen with the fluctuation the
machine measures after the move (`Fluctuation`: exponentially weighted σ of the position error
and of the velocity about their means) — what disturbances and noise leave and the pose loop
cannot remove — by noise_k·σ, capped at pos_tol_max_m / vel_tol_max_m_s, so a disturbed or
slightly mis-modelled UAV (heavier: it sags) still starts the lift, while one that cannot get
near its target still times out. The Pull guard wants the cable straight, the UAV not sinking
and the commanded thrust at thrust_ratio·m_v g (tension rising); if instead the cable goes slack
again or the UAV sinks (the load controller cannot hold a UAV on a slack cable), the machine goes
back to Setup over the measured load, at most `pull.retries` times. A load dragged over the
ground during Setup (a taut, tilted cable) moves the Setup target with it (`setup.retargets`).

Every mode has a timeout that counts from the end of its reference (its move), and a defined
abort:
- Setup does not converge → Land.
- Pull: cable not straight or thrust not reaching thrust_ratio·m_v g → SetDown (report); cable
  slack again after the retries → SetDown.
- Raise: the load has not left the ground liftoff_timeout_s into the phase (not enough thrust)
  → SetDown, Release, Land (report).
- Tension lost in Raise/Track/Hold/Lower (|T_v − T_l| < l − cable_slack_tol_m for
  cable_slack_dwell_s), a limit exceeded (tilt, swing, speed, geofence), a settle timeout, or
  `request_abort(reason)` from the app's failsafes → Hover (UAV holds where it is) → SetDown
  (if the load still hangs) → Release → Land beside the load. On that path further aborts and
  limit checks are ignored.
- SetDown never sees a slack cable → Land. Land not confirmed → Done, aborted.

References are continuous across transitions: each phase's trajectory starts where the previous
one ended (a load reference converts to a UAV one by + l e3, the cable hanging straight); only
Pull starts from the measured load (the reference switches from UAV to load there) and Hover
from the measured UAV position.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.control.base import Controller, ControllerSet
from companion.control.factory import set_preview_source
from companion.flight.guards import HYSTERESIS, DwellGuard, Fluctuation, angle_deg, level_quat, up_by, yaw_of
from companion.flight.limits import limit_exceeded, tilt_deg
from companion.flight.trajectories import (
    MIN_SNAP_PEAK,
    Hold,
    PaperRaise,
    Trajectory,
    Waypoints,
    blend_yaw_from,
    make_trajectory,
)
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3
from companion.model.vec3 import norm3, sub3

if TYPE_CHECKING:
    from companion.mission.schema import Mission

__all__ = [
    "DONE",
    "HOLD",
    "HOVER",
    "LAND",
    "LOWER",
    "MODES",
    "PULL",
    "RAISE",
    "RELEASE",
    "SETDOWN",
    "SETUP",
    "TRACK",
    "ModeMachine",
    "ModeStep",
    "Transition",
]

IDLE = "Idle"
SETUP = "Setup"
PULL = "Pull"
RAISE = "Raise"
TRACK = "Track"
HOLD = "Hold"
LOWER = "Lower"
SETDOWN = "SetDown"
RELEASE = "Release"
LAND = "Land"
HOVER = "Hover"
DONE = "Done"
MODES = (SETUP, PULL, RAISE, TRACK, HOLD, LOWER, SETDOWN, RELEASE, LAND, HOVER, DONE)
TAUT_MODES = frozenset({PULL, RAISE, TRACK, HOLD, LOWER})
# the hanging load's weight fed forward to the pose law (SetDown, Hover) ramps out over this once
# the load is within TOUCH_M of its ground height
TOUCH_M = 0.01
WEIGHT_RAMP_S = 0.5


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    from_mode: str
    to_mode: str
    reason: str


@dataclass(frozen=True, slots=True)
class ModeStep:
    t_s: float
    mode: str
    reference: Reference
    command: Command
    done: bool
    aborted: bool
    reason: str


class ModeMachine:
    """See the module docstring."""

    def __init__(self, mission: Mission, controllers: ControllerSet, params: CargoParams) -> None:
        self.mission = mission
        self.controllers = controllers
        self.params = params
        self.transitions: list[Transition] = []
        self._mode = IDLE
        self._aborted = False
        self._reason = ""
        self._pending_abort: str | None = None
        self._abort_path = False  # Hover and what follows it: no further aborts or limit checks
        self._t_enter = 0.0
        self._traj: Trajectory = Hold((0.0, 0.0, 0.0))
        self._controller: Controller = controllers.pose
        self._guard = DwellGuard(0.0)
        self._slack = DwellGuard(mission.failsafes.cable_slack_dwell_s)
        self._last_thrust_n = 0.0
        self._yaw = 0.0
        self._load_ground_z = 0.0
        self._uav_ground_z = 0.0
        self._load_max_z = -math.inf
        self._setup_target: Vec3 = (0.0, 0.0, 0.0)
        win = mission.phases.setup.window_s
        self._fl_pos = Fluctuation(win)  # the Setup position error after the move
        self._fl_vel = Fluctuation(win)  # the UAV velocity after the move
        self._pull_retries = 0
        self._retargets = 0
        self._setup_load: Vec3 = (0.0, 0.0, 0.0)  # where the load was when the Setup target was set
        self._sink = DwellGuard(mission.phases.pull.dwell_s)
        self._track_err = DwellGuard(mission.limits.track_error_dwell_s)
        self._landed = False
        self._abort_cause: str | None = None  # the first abort's reason: what a run reports
        self._slack_recoveries = 0  # load-law commands replaced by the slack recovery
        self._recovering = False
        self._weight_off_t: float | None = None  # when the load touched down (the weight ramps out)
        # the planned reference the preview sees: (absolute start time, trajectory) segments of
        # the previous, current and (once its start is fixed) next phase, one target
        self._plan: list[tuple[float, Trajectory]] = []
        self._next: tuple[str, float, Trajectory] | None = None
        self._has_preview = set_preview_source(controllers, self.planned_reference)
        self._handlers: dict[str, Callable[[CargoState, float], None]] = {
            SETUP: self._guard_setup,
            PULL: self._guard_pull,
            RAISE: self._guard_raise,
            TRACK: self._guard_track,
            HOLD: self._guard_hold,
            LOWER: self._guard_lower,
            SETDOWN: self._guard_set_down,
            RELEASE: self._guard_release,
            LAND: self._guard_land,
            HOVER: self._guard_hover,
        }

    # ----------------------------------------------------------------------------------------
    # public API

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def aborted(self) -> bool:
        return self._aborted

    @property
    def done(self) -> bool:
        return self._mode == DONE

    def request_abort(self, reason: str) -> None:
        """Ask for the abort path (Hover, then set the load down if it hangs, then Land) at the
        next step; a failsafe's entry point. Ignored (beyond being recorded) once on the abort
        path or landing, so a failsafe may call it every cycle; ignored entirely once done."""
        if self._mode == DONE:
            return
        if self._abort_path or self._mode == LAND:
            self._aborted = True
            self._reason = f"abort requested while in {self._mode}: {reason}"
            if self._abort_cause is None:
                self._abort_cause = self._reason
            return
        self._pending_abort = reason

    @property
    def reason(self) -> str:
        """What a run reports: the abort's cause once aborted, else the last transition's reason."""
        return self._abort_cause if self._aborted and self._abort_cause else self._reason

    @property
    def slack_recoveries(self) -> int:
        return self._slack_recoveries

    def planned_reference(self, t_abs_s: float) -> Reference:
        """The planned reference at an absolute time (the preview's source): the segment of the
        plan that covers it — the previous phase, the current one, or the next once its start
        time is fixed; beyond the plan, the last segment's end holds."""
        plan = self._plan or [(self._t_enter, self._traj)]
        t0, traj = plan[0]
        for seg in plan[1:]:
            if seg[0] <= t_abs_s:
                t0, traj = seg
        r = traj.sample(max(0.0, t_abs_s - t0))
        return Reference(t_abs_s, r.pos_enu_m, r.vel_enu_m_s, r.acc_enu_m_s2, r.jerk_enu_m_s3,
                         r.snap_enu_m_s4, r.yaw_rad, r.yaw_rate_rad_s, r.target)

    def step(self, state: CargoState) -> ModeStep:
        t = state.t_s
        if self._mode == IDLE:
            self._start(state)
        else:
            self._update(state)
        r = self._traj.sample(t - self._t_enter)
        ref = Reference(
            t,
            r.pos_enu_m,
            r.vel_enu_m_s,
            r.acc_enu_m_s2,
            r.jerk_enu_m_s3,
            r.snap_enu_m_s4,
            r.yaw_rad,
            r.yaw_rate_rad_s,
            r.target,
        )
        if self._mode == DONE and self._landed:
            cmd = Command(quat_wxyz=level_quat(self._yaw), thrust_n=0.0)
        elif self._controller is self.controllers.pose:
            cmd = self._controller.update(state, self._with_load_weight(state, ref))
        else:
            cmd = self._controller.update(state, ref)
            recovering = _tension_not_positive(state, cmd)
            if recovering:
                cmd = self._slack_recovery(state, ref, first=not self._recovering)
            self._recovering = recovering
        self._last_thrust_n = cmd.thrust_n
        return ModeStep(t, self._mode, ref, cmd, self._mode == DONE, self._aborted, self.reason)

    def _with_load_weight(self, state: CargoState, ref: Reference) -> Reference:
        """The pose controller flies the UAV alone; when it takes over a hanging load (SetDown
        after Lower, Hover after an abort), the load's weight is fed forward along the measured
        cable, so the hand-over from the load law has no thrust step ((m_v + m_l) g → m_v g
        dropped the load at 2-3× the set-down speed). It fades out as the cable slackens, and
        from the moment the load is within TOUCH_M of its ground height it ramps to zero over
        WEIGHT_RAMP_S: a load resting on the ground weighs nothing on the cable, and a weight
        still fed forward would hold the cable taut (no slack, SetDown times out)."""
        if self._mode not in (SETDOWN, HOVER) or ref.target != "uav":
            return ref
        p = self.params
        t = state.t_s
        if self._weight_off_t is None and state.load_pos_enu_m[2] - self._load_ground_z <= TOUCH_M:
            self._weight_off_t = t
        w_t = 1.0 if self._weight_off_t is None else 1.0 - (t - self._weight_off_t) / WEIGHT_RAMP_S
        dv = sub3(state.uav_pos_enu_m, state.load_pos_enu_m)
        d = norm3(dv)
        fade = self.mission.phases.set_down.cable_tol_m
        w_d = min((d - (self._l - fade)) / fade, 1.0)
        if d < 1e-9 or w_d <= 0.0 or w_t <= 0.0:
            return ref
        a = w_d * w_t * p.m_l_kg * p.g_m_s2 / (p.m_v_kg * d)  # m_l g along the cable unit vector, per m_v
        acc = ref.acc_enu_m_s2
        return Reference(ref.t_s, ref.pos_enu_m, ref.vel_enu_m_s,
                         (acc[0] + a * dv[0], acc[1] + a * dv[1], acc[2] + a * dv[2]),
                         ref.jerk_enu_m_s3, ref.snap_enu_m_s4, ref.yaw_rad, ref.yaw_rate_rad_s, "uav")

    def _slack_recovery(self, state: CargoState, ref: Reference, *, first: bool) -> Command:
        """The load law asks for a cable tension ≤ 0 or a downward cable (the load thrown up,
        above its reference): that cannot be commanded through a cable. The UAV alone (pose
        controller) follows the load reference one cable length up until the law asks for a
        positive tension again; a cable that stays slack trips the tension-lost guard."""
        self._slack_recoveries += 1
        if first:  # the pose law last ran modes ago: a fresh integration clock, not one long step
            self.controllers.pose.reset()
        uav_ref = Reference(ref.t_s, up_by(ref.pos_enu_m, self._l), ref.vel_enu_m_s, ref.acc_enu_m_s2,
                            ref.jerk_enu_m_s3, ref.snap_enu_m_s4, ref.yaw_rad, ref.yaw_rate_rad_s, "uav")
        cmd = self.controllers.pose.update(state, uav_ref)
        if tilt_deg(cmd.quat_wxyz) > self.mission.limits.tilt_max_deg:
            # the UAV itself is above and rising faster than gravity can stop it: fall with the
            # load (level, no thrust) rather than flip over to push down
            cmd = Command(quat_wxyz=level_quat(self._yaw), thrust_n=0.0, debug=cmd.debug)
        cmd.debug["slack_recovery"] = 1.0
        return cmd

    # ----------------------------------------------------------------------------------------
    # helpers

    @property
    def _l(self) -> float:
        return self.params.cable_length_m

    def _local(self, t: float) -> float:
        return t - self._t_enter

    def _ref_end(self) -> Reference:
        return self._traj.sample(self._traj.duration_s)

    def _ref_now(self, t: float) -> Reference:
        return self._traj.sample(self._local(t))

    def _uav_ref_pos(self, t: float) -> Vec3:
        """The current reference as a UAV position (a load reference + l e3)."""
        r = self._ref_now(t)
        return r.pos_enu_m if r.target == "uav" else up_by(r.pos_enu_m, self._l)

    def _past_move(self, t: float) -> float:
        """Time since the mode's reference ended (negative while it is still moving)."""
        return self._local(t) - self._traj.duration_s + 1e-9  # a step that lands on the end counts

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

    def _update_plan(self, prev: tuple[float, Trajectory] | None) -> None:
        """Publish the plan to the preview: the phase just left if it flew the same body, this
        one, and the next once its start time is fixed (the current reference's end, when the
        guard that ends this phase is only the reference's end)."""
        if not self._has_preview:
            return
        target = self._traj.sample(0.0).target
        keep = prev is not None and prev[1].sample(prev[1].duration_s).target == target
        self._plan = [prev] if keep and prev is not None else []
        self._plan.append((self._t_enter, self._traj))
        if self._abort_path:
            return
        nxt = self._plan_next()
        if nxt is not None:
            mode, traj = nxt
            t_next = self._t_enter + self._traj.duration_s
            self._next = (mode, t_next, traj)
            self._plan.append((t_next, traj))

    def _plan_next(self) -> tuple[str, Trajectory] | None:
        """The next phase's trajectory when it starts at the end of the current reference."""
        ph = self.mission.phases
        end = self._ref_end()
        if self._mode == RAISE and ph.raise_.settle_tol_m is None:
            tp = ph.track
            traj = make_trajectory(tp.trajectory, tp.params, end.pos_enu_m, end.yaw_rad, "load")
            return TRACK, blend_yaw_from(traj, end.yaw_rad)
        if self._mode == TRACK and ph.track.settle_tol_m is None:
            return HOLD, Hold(end.pos_enu_m, ph.hold.duration_s, end.yaw_rad, "load")
        if self._mode == HOLD and ph.delivery:
            return LOWER, self._lower_traj(end.pos_enu_m, end.yaw_rad)
        return None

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

    def _lower_traj(self, p: Vec3, yaw_rad: float) -> Trajectory:
        lp = self.mission.phases.lower
        assert lp is not None  # Lower is entered only on a delivery mission
        goal = (p[0], p[1], self._load_ground_z + lp.height_m)
        return Waypoints.from_speed(p, [goal], lp.speed_m_s, "min_snap", yaw_rad=yaw_rad, target="load")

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

    # ----------------------------------------------------------------------------------------
    # guards

    def _update(self, s: CargoState) -> None:
        t = s.t_s
        mode = self._mode
        if mode == DONE:
            return
        # the yaw every new phase starts from: the current reference's
        self._yaw = self._ref_now(t).yaw_rad
        if self._pending_abort is not None:
            reason, self._pending_abort = self._pending_abort, None
            self._to_hover(s, f"abort: {reason}")
            return
        if self._check_limits(s):
            return
        self._handlers[mode](s, t)

    def _check_limits(self, s: CargoState) -> bool:
        """The flight envelope (companion.flight.limits), checked here once for fly and simulate;
        a breach takes the abort path. Not on that path already, nor while landing."""
        if self._abort_path or self._mode in (LAND, DONE):
            return False
        # the load hangs in the taut modes but Pull (there it still rests on the ground)
        hangs = self._mode in TAUT_MODES and self._mode != PULL
        why = limit_exceeded(s, self.mission.limits, load_hangs=hangs)
        if why is None:
            return False
        self._to_hover(s, f"abort: {why}")
        return True

    def _slack_lost(self, s: CargoState, t: float) -> bool:
        """Tension lost: the cable shorter than l − tol (slack) — or longer than l + tol, which an
        intact cable cannot be (it broke, or the load state is wrong) — for the dwell → hover."""
        fs = self.mission.failsafes
        d = norm3(sub3(s.uav_pos_enu_m, s.load_pos_enu_m))
        tol = fs.cable_slack_tol_m
        off = abs(d - self._l)
        if self._slack.update(t, off > tol, off > tol / HYSTERESIS):
            if d < self._l:
                what = f"|Tv−Tl| = {d:.3f} m < l − {tol:g} m"
            else:
                what = f"|Tv−Tl| = {d:.3f} m > l + {tol:g} m: cable broken or load state wrong"
            self._to_hover(
                s, f"abort: tension lost in {self._mode} ({what} for {fs.cable_slack_dwell_s:g} s)"
            )
            return True
        return False

    def _timeout(self, s: CargoState, t: float, timeout_s: float) -> bool:
        return self._past_move(t) > timeout_s

    def _cable_tol(self) -> float:
        """How far short of l the measured |T_v − T_l| may be and the cable still count as
        straight: the larger of setup.cable_tol_m and setup.cable_tol_rel·l (the plant's cable
        length is itself known only to a few per cent)."""
        sp = self.mission.phases.setup
        return max(sp.cable_tol_m, sp.cable_tol_rel * self._l)

    def _guard_setup(self, s: CargoState, t: float) -> None:
        sp = self.mission.phases.setup
        l = self._l
        e = sub3(s.uav_pos_enu_m, self._setup_target)
        err = norm3(e)
        speed = norm3(s.uav_vel_enu_m_s)
        dv = sub3(s.uav_pos_enu_m, s.load_pos_enu_m)
        d = norm3(dv)
        swing = math.degrees(math.acos(max(-1.0, min(1.0, dv[2] / d)))) if d > 1e-9 else 0.0
        att = angle_deg(s.uav_quat_wxyz, level_quat(self._yaw))
        rate = norm3(s.uav_omega_flu_rad_s)
        moved = self._past_move(t) >= 0.0
        if moved and self._retargets < sp.retargets:
            lp, lp0 = s.load_pos_enu_m, self._setup_load
            shift = (lp[0] - lp0[0], lp[1] - lp0[1], 0.0)
            if math.hypot(shift[0], shift[1]) > max(
                sp.pos_tol_m, 0.5 * l * math.tan(math.radians(min(sp.swing_tol_deg, 80.0)))
            ):
                self._retarget_setup(s, shift)
                return
        # tolerances widen with the fluctuation measured after the move (disturbance, noise)
        sig_p = self._fl_pos.update(t, e) if moved else 0.0
        sig_v = self._fl_vel.update(t, s.uav_vel_enu_m_s) if moved else 0.0
        pos_max = sp.pos_tol_max_m if sp.pos_tol_max_m is not None else 0.5 * l
        vel_max = sp.vel_tol_max_m_s if sp.vel_tol_max_m_s is not None else 4.0 * sp.vel_tol_m_s
        pos_tol = min(sp.pos_tol_m + sp.noise_k * sig_p, pos_max)
        vel_tol = min(sp.vel_tol_m_s + sp.noise_k * sig_v, vel_max)
        cab_tol = self._cable_tol()
        enter = (
            moved
            and err <= pos_tol
            and speed <= vel_tol
            and d >= l - cab_tol
            and swing <= sp.swing_tol_deg
            and att <= sp.att_tol_deg
            and rate <= sp.rate_tol_rad_s
        )
        stay = (
            moved
            and err <= HYSTERESIS * pos_tol
            and speed <= HYSTERESIS * vel_tol
            and d >= l - HYSTERESIS * cab_tol
            and swing <= HYSTERESIS * sp.swing_tol_deg
            and att <= HYSTERESIS * sp.att_tol_deg
            and rate <= HYSTERESIS * sp.rate_tol_rad_s
        )
        if self._guard.update(t, enter, stay):
            self._to_pull(
                s,
                f"cable straight (|Tv−Tl| = {d:.3f} m ≥ l − {cab_tol:.3f} m, l = {l:g} m, swing "
                f"{swing:.1f}°) and UAV converged (error {err:.3f} m ≤ {pos_tol:.3f} m, speed "
                f"{speed:.3f} ≤ {vel_tol:.3f} m/s, attitude {att:.1f}°, rates {rate:.2f} rad/s) "
                f"for {sp.dwell_s:g} s"
                + (f"; target moved {self._retargets}× over the dragged load" if self._retargets else ""),
            )
        elif self._timeout(s, t, sp.timeout_s):
            self._to_land(
                s,
                f"abort: Setup timed out ({sp.timeout_s:g} s after the move; error {err:.3f} m "
                f"(tolerance {pos_tol:.3f} m), |Tv−Tl| = {d:.3f} m, swing {swing:.1f}°, "
                f"speed {speed:.3f} m/s)",
                abort=True,
            )

    def _guard_pull(self, s: CargoState, t: float) -> None:
        ph = self.mission.phases
        pp = ph.pull
        p = self.params
        d = norm3(sub3(s.uav_pos_enu_m, s.load_pos_enu_m))
        need = pp.thrust_ratio * p.m_v_kg * p.g_m_s2
        f = self._last_thrust_n
        lifted = s.load_pos_enu_m[2] - self._load_ground_z
        cab_tol = max(pp.cable_tol_m, ph.setup.cable_tol_rel * self._l)
        vz = s.uav_vel_enu_m_s[2]
        sink = 2.0 * ph.setup.vel_tol_m_s  # the UAV sinking faster than this: not pulling
        enter = d >= self._l - cab_tol and f >= need and vz >= -sink
        stay = d >= self._l - HYSTERESIS * cab_tol and f >= need * 0.95 and vz >= -HYSTERESIS * sink
        # slack again: short by more than the tolerance × hysteresis for failsafes.cable_slack_dwell_s
        slack = self._slack.update(t, d < self._l - HYSTERESIS * cab_tol, d < self._l - cab_tol)
        sinking = self._sink.update(t, vz < -sink, vz < -sink / HYSTERESIS)
        if self._guard.update(t, enter, stay):
            self._to_raise(
                s,
                f"cable straight (|Tv−Tl| = {d:.3f} m ≥ l − {cab_tol:.3f} m) and thrust {f:.2f} N ≥ "
                f"{need:.2f} N for {pp.dwell_s:g} s",
            )
        elif lifted > pp.liftoff_m:
            self._to_raise(
                s,
                f"load already {lifted:.3f} m off the ground (physics ahead of the guard; thrust {f:.2f} N)",
            )
        elif slack or sinking:
            what = (
                f"UAV sinking at {-vz:.2f} m/s" if sinking else f"cable slack (|Tv−Tl| = {d:.3f} m)"
            )
            if self._pull_retries < pp.retries:
                self._to_setup_again(
                    s,
                    f"{what} in Pull: back to Setup over the load "
                    f"(retry {self._pull_retries + 1} of {pp.retries})",
                )
            else:
                self._to_set_down(
                    s, f"abort: {what} in Pull after {pp.retries} retries", abort=True
                )
        elif self._timeout(s, t, pp.timeout_s):
            self._to_set_down(
                s,
                f"abort: Pull timed out after {pp.timeout_s:g} s (|Tv−Tl| = {d:.3f} m, thrust "
                f"{f:.2f} N < {need:.2f} N?)",
                abort=True,
            )

    def _guard_raise(self, s: CargoState, t: float) -> None:
        rp = self.mission.phases.raise_
        self._load_max_z = max(self._load_max_z, s.load_pos_enu_m[2])
        lifted = self._load_max_z - self._load_ground_z
        if lifted < rp.liftoff_m and (self._local(t) >= rp.liftoff_timeout_s or self._past_move(t) >= 0.0):
            max_n = getattr(getattr(self.mission, "vehicle", None), "max_total_thrust_n", None)
            of_max = f" of max {max_n:.2f} N" if isinstance(max_n, float) else ""
            self._to_set_down(
                s,
                f"abort: the load did not leave the ground within {rp.liftoff_timeout_s:g} s "
                f"of Raise (rose {lifted:.3f} m, thrust {self._last_thrust_n:.2f} N{of_max}): set down",
                abort=True,
            )
            return
        if lifted >= rp.liftoff_m and self._slack_lost(s, t):
            return
        self._end_of_reference(s, t, rp.settle_tol_m, rp.timeout_s, self._to_track, "raised")

    def _end_of_reference(
        self,
        s: CargoState,
        t: float,
        settle_tol: float | None,
        timeout_s: float,
        nxt: Callable[[CargoState, str], None],
        what: str,
    ) -> None:
        if self._past_move(t) < 0.0:
            return
        if settle_tol is None:
            nxt(s, f"{what}: reference finished")
            return
        err = norm3(sub3(s.load_pos_enu_m, self._ref_end().pos_enu_m))
        if self._guard.update(t, err <= settle_tol, err <= HYSTERESIS * settle_tol):
            nxt(s, f"{what}: load within {settle_tol:g} m of the reference (error {err:.3f} m)")
        elif self._timeout(s, t, timeout_s):
            self._to_hover(
                s, f"abort: {self._mode} did not settle within {timeout_s:g} s (error {err:.3f} m)"
            )

    def _track_error_exceeded(self, s: CargoState, t: float) -> bool:
        """The load farther than limits.track_error_max_m from its reference for the dwell: the
        mission is not flying within its limits → the abort path (and not `completed`)."""
        lim = self.mission.limits
        err = norm3(sub3(s.load_pos_enu_m, self._ref_now(t).pos_enu_m))
        if self._track_err.update(t, err > lim.track_error_max_m, err > lim.track_error_max_m / HYSTERESIS):
            self._to_hover(
                s, f"abort: {self._mode} error {err:.3f} m > limit {lim.track_error_max_m:g} m "
                f"(limits.track_error_max_m) for {lim.track_error_dwell_s:g} s"
            )
            return True
        return False

    def _guard_track(self, s: CargoState, t: float) -> None:
        tp = self.mission.phases.track
        if self._slack_lost(s, t) or self._track_error_exceeded(s, t):
            return
        self._end_of_reference(s, t, tp.settle_tol_m, tp.timeout_s, self._to_hold, "trajectory done")

    def _guard_hold(self, s: CargoState, t: float) -> None:
        if self._slack_lost(s, t) or self._track_error_exceeded(s, t):
            return
        if self._past_move(t) >= 0.0:
            if self.mission.phases.delivery:
                self._to_lower(s, "hold done: lowering")
            else:
                self._to_done(s, "hold done: mission complete (load held in hover)")

    def _guard_lower(self, s: CargoState, t: float) -> None:
        lp = self.mission.phases.lower
        assert lp is not None  # Lower is entered only on a delivery mission
        if self._slack_lost(s, t):
            return
        self._end_of_reference(s, t, lp.settle_tol_m, lp.timeout_s, self._to_set_down, "lowered")

    def _guard_set_down(self, s: CargoState, t: float) -> None:
        sp = self.mission.phases.set_down
        d = norm3(sub3(s.uav_pos_enu_m, s.load_pos_enu_m))
        vload = norm3(s.load_vel_enu_m_s)
        h = s.load_pos_enu_m[2] - self._load_ground_z
        enter = d < self._l - sp.cable_tol_m and vload <= sp.vel_tol_m_s and h <= sp.ground_tol_m
        stay = (
            d < self._l - sp.cable_tol_m / HYSTERESIS
            and vload <= HYSTERESIS * sp.vel_tol_m_s
            and h <= HYSTERESIS * sp.ground_tol_m
        )
        if self._guard.update(t, enter, stay):
            self._to_release(
                s,
                f"load on the ground, cable slack (|Tv−Tl| = {d:.3f} m, load speed "
                f"{vload:.3f} m/s) for {sp.dwell_s:g} s",
            )
        elif self._timeout(s, t, sp.timeout_s):
            self._to_land(
                s,
                f"abort: SetDown saw no slack cable within {sp.timeout_s:g} s (|Tv−Tl| = {d:.3f} m)",
                abort=True,
            )

    def _guard_release(self, s: CargoState, t: float) -> None:
        if self._past_move(t) >= 0.0:
            self._to_land(s, "released: landing beside the load")

    def _guard_land(self, s: CargoState, t: float) -> None:
        lp = self.mission.phases.land
        h = s.uav_pos_enu_m[2] - self._uav_ground_z
        speed = norm3(s.uav_vel_enu_m_s)
        enter = h <= lp.touchdown_tol_m and speed <= lp.vel_tol_m_s
        stay = h <= HYSTERESIS * lp.touchdown_tol_m and speed <= HYSTERESIS * lp.vel_tol_m_s
        if self._guard.update(t, enter, stay):
            self._to_done(s, f"landed (height {h:.3f} m, speed {speed:.3f} m/s for {lp.dwell_s:g} s)")
        elif self._timeout(s, t, lp.timeout_s):
            self._to_done(
                s, f"abort: touchdown not confirmed within {lp.timeout_s:g} s (height {h:.3f} m)", abort=True
            )

    def _guard_hover(self, s: CargoState, t: float) -> None:
        if self._past_move(t) < 0.0:
            return
        lifted = s.load_pos_enu_m[2] - self._load_ground_z
        if lifted > self.mission.phases.pull.liftoff_m:
            # the load still hangs: set it down first, so the landing point is beside where it lies
            self._to_set_down(
                s, f"hovered after abort: setting the load down (it is {lifted:.2f} m up)", abort=True
            )
        else:
            self._to_land(s, "hovered after abort: landing")


def _tension_not_positive(state: CargoState, cmd: Command) -> bool:
    """The load law's command asks the cable to push: its desired cable direction q_c^d = A/|A|
    points down, or the tension it commands, m_l (q_c·A) = m_l |A| (q_c·q_c^d), is ≤ 0 (q_c the
    measured cable direction, load → UAV)."""
    dbg = cmd.debug
    if "qcd_z" not in dbg:
        return False
    if dbg["qcd_z"] <= 0.0:
        return True
    dv = sub3(state.uav_pos_enu_m, state.load_pos_enu_m)
    return dv[0] * dbg["qcd_x"] + dv[1] * dbg["qcd_y"] + dv[2] * dbg["qcd_z"] <= 0.0


def _fmt(p: Vec3) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
