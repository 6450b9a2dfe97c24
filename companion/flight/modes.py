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

The machine is split by job: its state and the mode names (`mode_state`), the guards
(`mode_guards`), entering each mode (`mode_entries`), the planned reference the preview sees
(`mode_plan`) and the load-law/pose-law hand-overs and slack recovery (`mode_handover`); this
module joins them into `ModeMachine` and runs one step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from companion.flight.guards import level_quat
from companion.flight.limits import Envelope
from companion.flight.mode_guards import ModeGuards
from companion.flight.mode_handover import ModeHandover, tension_not_positive
from companion.flight.mode_state import (
    DONE,
    HOLD,
    HOVER,
    IDLE,
    LAND,
    LOWER,
    PULL,
    RAISE,
    SETDOWN,
    SETUP,
    TAUT_MODES,
    TRACK,
)
from companion.flight.trajectories import Trajectory
from companion.model.named_tuples import from_fields
from companion.model.state import CargoParams, CargoState, Command, Reference

if TYPE_CHECKING:
    from companion.control.base import ControllerSet
    from companion.mission.schema import Mission

__all__ = [
    "ModeMachine",
    "ModeStep",
    "SpanView",
]

# the modes whose steps a compiled span may take (companion.offline.span): the taut ones in which
# the load hangs and the load law flies a trajectory (their guards: the tension, the track error,
# the move's end), and Setup while it moves (the pose law; its guard waits for the move's end)
SPAN_TAUT_MODES = frozenset({RAISE, TRACK, HOLD, LOWER})
SPAN_MODES = SPAN_TAUT_MODES | {SETUP}


class ModeStep(NamedTuple):
    """One step of the machine. A typed NamedTuple rather than a frozen dataclass: one is built
    every control step, and a frozen dataclass's __init__ costs twice as much."""

    t_s: float
    mode: str
    reference: Reference
    command: Command
    done: bool
    aborted: bool
    reason: str


_mode_step = from_fields(ModeStep)


@dataclass(frozen=True, slots=True)
class SpanView:
    """What a compiled span of a mode needs of the machine (`ModeMachine.span_view`): the mode
    and its trajectory (its local time is t − t_enter_s; its move ends at t_enter_s + duration),
    and the numbers of its guards and of the envelope."""

    mode: str
    trajectory: Trajectory
    t_enter_s: float
    cable_length_m: float
    slack_tol_m: float  # the tension-lost guard: | |Tv − Tl| − l | > this starts it
    track_error_max_m: float  # Track and Hold: a load error > this starts the track-error guard
    load_ground_z_m: float
    load_max_z_m: float  # Raise: the load's highest z so far
    liftoff_m: float  # Raise: the lift that counts as off the ground
    liftoff_timeout_s: float
    setup_timeout_s: float  # Setup: how long after its move it may take to converge
    envelope: Envelope


class ModeMachine(ModeGuards, ModeHandover):
    """See the module docstring."""

    def __init__(self, mission: Mission, controllers: ControllerSet, params: CargoParams) -> None:
        super().__init__(mission, controllers, params)
        self._envelope = Envelope(mission.limits)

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

    def span_view(self) -> SpanView | None:
        """The machine's state when its next steps may be taken by a compiled span (a mode of
        SPAN_MODES flown by its law: the load law in the taut ones, the pose law in Setup; no
        abort asked or under way; the guards' dwell timers idle), else None. Those steps then
        change only what `span_flown` sets."""
        mode = self._mode
        if mode not in SPAN_MODES or self._abort_path or self._aborted or self._pending_abort is not None:
            return None
        if mode == SETUP:
            if self._controller is not self.controllers.pose or self._guard.since is not None:
                return None
        elif (self._controller is not self.controllers.load or self._slack.since is not None
                or (mode in (TRACK, HOLD) and self._track_err.since is not None)):
            return None
        ph = self.mission.phases
        return SpanView(mode, self._traj, self._t_enter, self._l, self._slack_tol, self._track_err_max,
                        self._load_ground_z, self._load_max_z, ph.raise_.liftoff_m,
                        ph.raise_.liftoff_timeout_s, ph.setup.timeout_s, self._envelope)

    def span_flown(self, load_max_z_m: float, last_thrust_n: float, yaw_rad: float) -> None:
        """What steps taken by a compiled span leave behind: the load's highest z (Raise), the
        last commanded thrust, the reference's yaw at the last step, and in a taut mode no slack
        recovery under way."""
        self._load_max_z = load_max_z_m
        self._last_thrust_n = last_thrust_n
        self._yaw = yaw_rad
        if self._mode in SPAN_TAUT_MODES:
            self._recovering = False

    def step(self, state: CargoState) -> ModeStep:
        t = state.t_s
        mode = self._mode
        if mode == IDLE:
            self._start(state)
        elif mode != DONE:
            self._update(state, t)
        # the reference at t: the guards' sample (mode_state._ref_now's memo) unless they changed it
        ref = self._memo_ref
        if not (self._traj is self._memo_traj and t == self._memo_t and self._t_enter == self._memo_t_enter):
            ref = self._ref_now(t)
        mode = self._mode
        controller = self._controller
        if mode == DONE and self._landed:
            cmd = Command(quat_wxyz=level_quat(self._yaw), thrust_n=0.0)
        elif controller is self.controllers.pose:
            if mode in (SETDOWN, HOVER):
                cmd = controller.update(state, self._with_load_weight(state, ref))
            else:
                cmd = controller.update(state, ref)
        else:
            cmd = controller.update(state, ref)
            recovering = tension_not_positive(state, cmd)
            if recovering:
                cmd = self._slack_recovery(state, ref, first=not self._recovering)
            self._recovering = recovering
        self._last_thrust_n = cmd.thrust_n
        aborted = self._aborted
        reason = self._abort_cause if aborted and self._abort_cause else self._reason
        return _mode_step((t, mode, ref, cmd, mode == DONE, aborted, reason))

    # ----------------------------------------------------------------------------------------
    # guards

    def _update(self, s: CargoState, t: float) -> None:
        """The guards of the current mode (not Idle, not Done) at `t` = s.t_s."""
        mode = self._mode
        # the yaw every new phase starts from: the current reference's
        self._yaw = self._ref_now(t).yaw_rad
        if self._pending_abort is not None:
            reason, self._pending_abort = self._pending_abort, None
            self._to_hover(s, f"abort: {reason}")
            return
        # the flight envelope (companion.flight.limits), checked here once for fly and simulate;
        # a breach takes the abort path. Not on that path already, nor while landing.
        if not self._abort_path and mode != LAND:
            why = self._envelope.exceeded(s, load_hangs=mode in _LOAD_HANGS)
            if why is not None:
                self._to_hover(s, f"abort: {why}")
                return
        self._guards[mode](s, t)


# the modes in which the load hangs from the cable: the taut ones but Pull (there it still rests
# on the ground); the swing limit applies only in these
_LOAD_HANGS = TAUT_MODES - {PULL}
