"""Compiled spans of the offline closed loop: while the mission flies a taut mode (Raise, Track,
Hold, Lower) on a trajectory with compiled derivatives, with the project's load law (dq or
geometric) under integral action, on the nominal measurement (no noise), with no disturbance or
one whose values can be read ahead (Monte Carlo's Ornstein-Uhlenbeck and constant ones:
`sitl_sim.plant.disturbance.ReadAheadDisturbance`), the loop's control steps run many at a time
in one compiled call (`companion.offline.span_kernel.span_steps`) instead of one Python step each.
The same floats: the kernel is composed of the very kernels the Python step calls, in the same
order, and it stops before any step on which something other than "stay in the mode" could
happen (a guard's condition, a limit near, a slack command, a physics event), which the Python
step then takes with all its rules. tests/test_offline_span.py holds every mission's rows, with
and without spans, to the last bit (run.csv byte for byte, a Monte Carlo study run for run).

`CompiledSpans.for_loop(built).run(n_max, append_block)` flies up to n_max steps (at most a block of
256) and hands their rows over as one block (`RunColumns.append_block`); 0 means the Python step
must take the next step. What the span reads and leaves behind goes through each object's own
accessors (`ModeMachine.span_view` / `span_flown`, `IntegralController.fused_kernel`,
`MissionStep.lead`, `Plant.kernel_arrays` / `disturbance_ahead` / `kernel_advanced`,
`InnerLoopSim.kernel_arrays`): the compiled twin of their steps for this one case.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from companion.control.dq_load import DQLoadController
from companion.control.dq_pose import DQPoseController
from companion.control.estimation import IntegralController
from companion.control.geometric import GeometricLoadController, GeometricPoseController
from companion.flight.mode_state import HOLD, LOWER, RAISE, SETUP, TRACK
from companion.flight.modes import SpanView
from companion.flight.trajectories.base import Hold
from companion.flight.trajectories.paper import PaperRaise, PaperTrack
from companion.flight.trajectories.waypoints import Waypoints
from companion.logs.columns import AppendBlock
from companion.offline import span_kernel as SK
from companion.offline.closed_loop import ClosedLoop, InnerLoopActuator, TorqueActuator
from companion.offline.measure import DIVERGED_DIST_M, DIVERGED_SPEED_M_S

_MODE_CODES = {RAISE: SK.RAISE, TRACK: SK.TRACK, HOLD: SK.HOLD, LOWER: SK.LOWER, SETUP: SK.SETUP}
# each law's code and debug names, in its Command's order (the law's, then the estimate's)
_EST = ("est_thrust_frac", "est_force_x_n", "est_force_y_n")
_LAWS: dict[type, tuple[int, tuple[str, ...]]] = {
    DQLoadController: (SK.LAW_DQ, ("load_pos_err_m", "cable_dir_err_deg", "swing_deg", "att_err_deg",
                                   "qcd_x", "qcd_y", "qcd_z", "force_x_n", "force_y_n", "force_z_n", *_EST)),
    GeometricLoadController: (SK.LAW_GEOMETRIC, ("load_pos_err_m", "cable_dir_err_rad", "att_err_rad",
                                                 "p_c_x", "p_c_y", "p_c_z", "qcd_x", "qcd_y", "qcd_z",
                                                 "force_x_n", "force_y_n", "force_z_n", *_EST)),
    DQPoseController: (SK.LAW_DQ_POSE, ("uav_pos_err_m", "uav_vel_err_m_s", "att_err_deg", "force_x_n",
                                        "force_y_n", "force_z_n", *_EST)),
    GeometricPoseController: (SK.LAW_GEOMETRIC_POSE, ("uav_pos_err_m", "att_err_rad", *_EST)),
}
# the same classes, for mypy's narrowing of the law that `_law` looks up in _LAWS
_KNOWN = (DQLoadController, GeometricLoadController, DQPoseController, GeometricPoseController)
_EMPTY = np.zeros(1)
_NO_D = np.zeros((1, 9))  # the disturbance rows of an undisturbed plant (not read)
_NO_SEGMENTS = np.zeros((1, 1))  # the waypoint segments of another trajectory (not read)


class _Law(NamedTuple):
    """One law as the span kernel takes it (the state arrays are updated in place)."""

    code: int
    debug_keys: tuple[str, ...]
    consts: np.ndarray
    flat: bool
    commanded: bool
    est_consts: np.ndarray
    shared: np.ndarray
    own: np.ndarray
    at_uav: bool


def _law(ctrl: Any, target: str) -> _Law | None:
    """The fused law of `ctrl` for references of `target`, when it is one the kernel composes."""
    fused = ctrl.fused_kernel() if type(ctrl) is IntegralController else None
    if fused is None or fused[3] != target:
        return None
    inner, (ce, shared, own), at_uav, _ = fused
    known = _LAWS.get(type(inner))
    if known is None or not isinstance(inner, _KNOWN):
        return None
    flat, commanded = inner.kernel_flags if isinstance(inner, GeometricLoadController) else (False, False)
    return _Law(known[0], known[1], inner.kernel_constants, flat, commanded, ce, shared, own, at_uav)


class CompiledSpans:
    """See the module docstring. Built once per closed loop by `for_loop` (None when the loop is
    not of the kind a span flies: another actuator, no law the kernel composes)."""

    def __init__(self, built: ClosedLoop, laws: dict[str, _Law], block: int) -> None:
        self.stepper = built.stepper
        self.machine = built.stepper.machine
        self.plant: Any = built.plant
        act = built.actuator
        self.inner: Any = act.inner if isinstance(act, InnerLoopActuator) else None
        self.laws = laws  # by reference target: "load" (taut modes), "uav" (Setup)
        self.block = block
        self.per_step = round(built.control_dt_s / self.plant.dt_s)
        self._rows = np.empty((block, SK.ROW_LEN))
        self._dbg = np.empty((block, SK.DEBUG_LEN))
        self._plan_key: tuple[Any, ...] | None = None
        self._plan: tuple[Any, ...] | None = None
        self.steps = 0  # control steps flown in spans (what a test or benchmark reads)
        self.last_t_s = 0.0  # the time of the last of them

    @classmethod
    def for_loop(cls, built: ClosedLoop, block: int = 256) -> CompiledSpans | None:
        act, st = built.actuator, built.stepper
        if type(act) is TorqueActuator:
            if st.wire:
                return None
        elif type(act) is InnerLoopActuator:
            if not st.wire or st.rate_ff != "lead" or st.lead_gains is None:
                return None
        else:
            return None
        cs = st.machine.controllers
        pairs = (("load", _law(cs.load, "load")), ("uav", _law(cs.pose, "uav")))
        laws = {target: law for target, law in pairs if law is not None}
        return cls(built, laws, block) if laws else None

    def _plan_for(self, view: SpanView) -> tuple[Any, ...] | None:
        """(the law, trajectory kind, its numbers, start, duration and yaw, the guards' numbers)
        of the mode `view` shows, made once per mode entry; None when its trajectory has no
        compiled sample or its law none the kernel composes."""
        traj = view.trajectory
        key = (view.mode, traj, view.t_enter_s, view.load_ground_z_m)
        if key == self._plan_key:
            return self._plan
        tk, wk = _EMPTY, _NO_SEGMENTS
        dwell, snap = 0.0, False
        if isinstance(traj, PaperTrack):
            tkind, tk, target, yaw = SK.TRAJ_TRACK, traj.kernel_numbers, traj.target, traj.yaw_rad
        elif isinstance(traj, PaperRaise):
            tkind, tk, target, yaw = SK.TRAJ_RAISE, traj.kernel_numbers, traj.target, traj.yaw_rad
        elif isinstance(traj, Waypoints):
            tkind, wk, target, yaw = SK.TRAJ_WAYPOINTS, traj.kernel_numbers, traj.target, traj.yaw_rad
            dwell, snap = traj.dwell_s, traj.kind == "min_snap"
        elif isinstance(traj, Hold):
            tkind, tk = SK.TRAJ_HOLD, np.array(traj.pos_enu_m, np.float64)
            target, yaw = traj.target, traj.yaw_rad
        else:
            tkind, target, yaw = -1, "", 0.0
        law = self.laws.get(target)
        plan = None
        if tkind >= 0 and law is not None and target == ("uav" if view.mode == SETUP else "load"):
            cos_tilt, speed2, fence, cos_swing = view.envelope.cheap_bounds
            gp = np.zeros(SK.G_LEN)
            gp[SK.G_MODE] = _MODE_CODES[view.mode]
            gp[SK.G_L] = view.cable_length_m
            gp[SK.G_SLACK_TOL] = view.slack_tol_m
            gp[SK.G_TRACK_ERR] = view.track_error_max_m
            gp[SK.G_COS_TILT] = cos_tilt
            gp[SK.G_SPEED2] = speed2
            gp[SK.G_FENCE:SK.G_FENCE + 6] = fence
            gp[SK.G_COS_SWING] = cos_swing
            gp[SK.G_LIFTOFF_M] = view.liftoff_m
            gp[SK.G_LIFTOFF_T] = view.liftoff_timeout_s
            gp[SK.G_GROUND_Z] = view.load_ground_z_m
            gp[SK.G_DIV_D] = DIVERGED_DIST_M
            gp[SK.G_DIV_V] = DIVERGED_SPEED_M_S
            gp[SK.G_SETUP_TIMEOUT] = view.setup_timeout_s
            gp[SK.G_DWELL] = dwell
            gp[SK.G_SNAP] = 1.0 if snap else 0.0
            plan = (law, target, tkind, tk, wk, float(view.t_enter_s), float(traj.duration_s), float(yaw), gp)
        self._plan_key, self._plan = key, plan
        return plan

    def run(self, n_max: int, append_block: AppendBlock) -> int:
        """Up to n_max (at most one block of) control steps in one span; their rows to
        `append_block`. Returns the steps flown (0: the Python step takes the next one)."""
        view = self.machine.span_view() if n_max > 0 else None
        if view is None:
            return 0
        plan = self._plan_for(view)
        if plan is None:
            return 0
        law, target, tkind, tk, wk, t_enter, t_dur, yaw, gp = plan
        p = self.plant
        if p.t_s - t_enter - t_dur + 1e-9 >= 0.0:
            return 0  # the move has ended: the Python guards settle it (mode_guards._past_move)
        inner = self.inner
        if inner is not None:
            lead_obj = self.stepper.lead
            lead = lead_obj.kernel_state(self.stepper.mapper) if lead_obj is not None else None
            if lead is None or inner.holds_rate_ff:
                return 0  # the Python step makes the lead, or loads the thrust curve, first
            G, S, qd, sp, last = inner.kernel_arrays()
            tmax = float(p.params.max_thrust_per_rotor_n)
            ws, wc = 1.0, 1.0
        else:
            G = S = qd = sp = last = lead = _EMPTY
            tmax = 0.0
            ws, wc = p.wrench_constants()
        n = min(self.block, n_max)
        D = p.disturbance_ahead(n * self.per_step)
        if D is None:
            return 0  # a disturbance that cannot be read ahead: every step in Python
        use_d = D.shape[0] > 0
        if use_d:
            n = min(n, D.shape[0] // self.per_step)
            if n == 0:
                return 0  # the read-ahead ends inside this control period: the plant's own step
        else:
            D = _NO_D
        x, P, M, U, eta = p.kernel_arrays()
        done, t_plant, max_z, drift, sats, thrust, yaw_last = SK.span_steps(
            x, P, M, U, eta, p.dt_s, self.per_step, p.t_s, n, inner is not None, G, S, qd, sp, last, tmax,
            lead, ws, wc, law.code, law.consts, law.est_consts, law.shared, law.own, law.at_uav, law.flat,
            law.commanded, tkind, tk, wk, t_enter, t_dur, yaw, view.load_max_z_m, gp, self._rows, self._dbg,
            D, use_d)
        if done:
            p.kernel_advanced(t_plant, drift, done * self.per_step if use_d else 0)
            self.machine.span_flown(max_z, thrust, yaw_last)
            if sats:
                self.stepper.mapper.saturation_count += sats
            self.last_t_s = float(self._rows[done - 1, 0])
            keys = law.debug_keys
            append_block(view.mode, target, self._rows[:done], keys, self._dbg[:done, :len(keys)])
            self.steps += done
        return int(done)
