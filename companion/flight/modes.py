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
from companion.flight.guards import HYSTERESIS, DwellGuard, Fluctuation, angle_deg, level_quat, up_by, yaw_of
from companion.flight.limits import limit_exceeded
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
        self._ref_memo: tuple[Trajectory, float, Reference] | None = None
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
        self._landed = False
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
            return
        self._pending_abort = reason

    def step(self, state: CargoState) -> ModeStep:
        t = state.t_s
        if self._mode == IDLE:
            self._start(state)
        else:
            self._update(state)
        r = self._ref_now(t)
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
        else:
            cmd = self._controller.update(state, ref)
        self._last_thrust_n = cmd.thrust_n
        return ModeStep(t, self._mode, ref, cmd, self._mode == DONE, self._aborted, self._reason)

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
        # trajectories are pure functions of time: the guards' sample is reused by `step` when
        # the step stayed in its mode (one sample per control step instead of two)
        traj, local = self._traj, self._local(t)
        memo = self._ref_memo
        if memo is not None and memo[0] is traj and memo[1] == local:
            return memo[2]
        r = traj.sample(local)
        self._ref_memo = (traj, local, r)
        return r

    def _uav_ref_pos(self, t: float) -> Vec3:
        """The current reference as a UAV position (a load reference + l e3)."""
        r = self._ref_now(t)
        return r.pos_enu_m if r.target == "uav" else up_by(r.pos_enu_m, self._l)

    def _past_move(self, t: float) -> float:
        """Time since the mode's reference ended (negative while it is still moving)."""
        return self._local(t) - self._traj.duration_s + 1e-9  # a step that lands on the end counts

    def _enter(self, t: float, mode: str, traj: Trajectory, reason: str, *, abort: bool = False) -> None:
        self.transitions.append(Transition(t, self._mode, mode, reason))
        controller = self.controllers.load if mode in TAUT_MODES else self.controllers.pose
        if controller is not self._controller:
            controller.reset()
        self._controller = controller
        self._mode = mode
        self._t_enter = t
        # a trajectory whose own yaw starts elsewhere (tangent yaw) joins the current yaw smoothly
        self._traj = blend_yaw_from(traj, self._yaw) if self.transitions[:-1] else traj
        self._guard = DwellGuard(self._dwell_for(mode))
        self._slack.reset()
        self._sink.reset()
        self._fl_pos.reset()
        self._fl_vel.reset()
        self._reason = reason
        if abort:
            self._aborted = True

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
        target = (
            ph.setup.target_enu_m if ph.setup.target_enu_m is not None else up_by(s.load_pos_enu_m, self._l)
        )
        self._setup_target = target
        self._setup_load = s.load_pos_enu_m
        if ph.setup.profile == "step":
            traj: Trajectory = Hold(target, 0.0, self._yaw, "uav")
        else:
            traj = Waypoints(
                s.uav_pos_enu_m, (target,), (ph.setup.duration_s,), "min_snap", 0.0, self._yaw, "fixed", "uav"
            )
        self._enter(s.t_s, SETUP, traj, f"start: fly to {_fmt(target)} above the load, cable slack")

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
        """The load was dragged during Setup: move the Setup target by the same horizontal shift,
        from where the reference is now, at the landing speed. Not a mode change (no transition);
        the move's end restarts the timeout and the guard."""
        self._retargets += 1
        old = self._setup_target
        target = (old[0] + shift[0], old[1] + shift[1], old[2])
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
        p = self._ref_end().pos_enu_m
        goal = (p[0], p[1], self._load_ground_z + lp.height_m)
        traj = Waypoints.from_speed(p, [goal], lp.speed_m_s, "min_snap", yaw_rad=self._yaw, target="load")
        self._enter(s.t_s, LOWER, traj, reason)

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

    def _guard_track(self, s: CargoState, t: float) -> None:
        tp = self.mission.phases.track
        if self._slack_lost(s, t):
            return
        self._end_of_reference(s, t, tp.settle_tol_m, tp.timeout_s, self._to_hold, "trajectory done")

    def _guard_hold(self, s: CargoState, t: float) -> None:
        if self._slack_lost(s, t):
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


def _fmt(p: Vec3) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})"
