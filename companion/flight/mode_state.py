"""The mode machine's state: the mode names, the `Transition` record, and `ModeState` — what the
machine remembers between steps (mode, reference, guards, ground heights, counters) and the
helpers that read the current reference. Pure core, like `companion.flight.modes`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.control.base import Controller, ControllerSet
from companion.flight.guards import DwellGuard, Fluctuation, up_by
from companion.flight.trajectories import Hold, Trajectory
from companion.model.state import CargoParams, Reference, Vec3

if TYPE_CHECKING:
    from companion.mission.schema import Mission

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


class ModeState:
    """The state every part of the machine shares (see companion.flight.modes)."""

    def __init__(self, mission: Mission, controllers: ControllerSet, params: CargoParams) -> None:
        self.mission = mission
        self.controllers = controllers
        self.params = params
        self._l = params.cable_length_m  # the nominal cable length (m), read by every guard
        self.transitions: list[Transition] = []
        self._mode = IDLE
        self._aborted = False
        self._reason = ""
        self._pending_abort: str | None = None
        self._abort_path = False  # Hover and what follows it: no further aborts or limit checks
        self._t_enter = 0.0
        self._traj: Trajectory = Hold((0.0, 0.0, 0.0))
        # the last sample of the current reference: trajectory, its start, the time, the sample
        self._memo_traj: Trajectory | None = None
        self._memo_t_enter = 0.0
        self._memo_t = 0.0
        self._memo_ref = Reference(0.0, (0.0, 0.0, 0.0))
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

    def _local(self, t: float) -> float:
        return t - self._t_enter

    def _ref_end(self) -> Reference:
        return self._traj.sample(self._traj.duration_s)

    def _ref_now(self, t: float) -> Reference:
        """The current reference at `t` on the machine's clock (`Reference.t_s` = t)."""
        # trajectories are pure functions of time: the guards' sample is reused by `step` when
        # the step stayed in its mode (one sample per control step instead of two)
        traj, t_enter = self._traj, self._t_enter
        if traj is self._memo_traj and t == self._memo_t and t_enter == self._memo_t_enter:
            return self._memo_ref
        r = traj.sample(t - t_enter, t)
        self._memo_traj, self._memo_t_enter, self._memo_t, self._memo_ref = traj, t_enter, t, r
        return r

    def _uav_ref_pos(self, t: float) -> Vec3:
        """The current reference as a UAV position (a load reference + l e3)."""
        r = self._ref_now(t)
        return r.pos_enu_m if r.target == "uav" else up_by(r.pos_enu_m, self._l)

    def _past_move(self, t: float) -> float:
        """Time since the mode's reference ended (negative while it is still moving)."""
        return t - self._t_enter - self._traj.duration_s + 1e-9  # a step that lands on the end counts
