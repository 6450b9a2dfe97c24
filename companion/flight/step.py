"""The one mission step, shared by `companion fly` and `companion simulate` (and Monte Carlo).

    measured CargoState → mode machine (guards, the flight envelope, the mode's reference)
                        → the mode's controller (Command: attitude, newtons, rate feed-forward)
                        → the MAVLink boundary (companion.link.boundary: thrust mapping,
                          attitude lead, ENU/FLU → NED/FRD)
                        → the SET_ATTITUDE_TARGET fields, exactly as they go on the wire.

`fly` (companion.app.offboard) gets the state from the vehicle's telemetry and sends the setpoint
over MAVLink; `simulate` (companion.offline.simulate) gets it from the plant and hands the same
setpoint to a stand-in of PX4's inner loop. Nothing else differs between the two.

`build_machine(mission)` is the one place that builds the mode machine and its controllers from a
`Mission`; `thrust_mapper(mission)` the one place that picks the thrust curve's hover point
before the autopilot has been asked (`link.mpc_thr_hover`, else the nominal vehicle's).

Pure core: no I/O, no asyncio, no printing.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

from companion.control.factory import GainsError, make_controller_set
from companion.control.kernels import warm_up
from companion.flight import trajectories
from companion.flight.mode_state import Transition
from companion.flight.modes import ModeMachine, ModeStep
from companion.link import boundary
from companion.link.boundary import (
    AttitudeTargetNedFrd,
    SetpointRateLead,
    ThrustMapper,
    attitude_target,
)
from companion.mission.schema import Mission, MissionError
from companion.model.named_tuples import from_fields
from companion.model.state import CargoState, Command, Vec3

# how the attitude setpoint's rate reaches the autopilot: "lead" rotates the setpoint ahead by
# its measured rate of change through the autopilot's attitude P gains (boundary.SetpointRateLead;
# without known gains no lead); "rates" sends the controller's feed-forward beside the quaternion
# (type_mask 0: only for autopilots that honour it, PX4 does not); "none" drops it
RateFeedForward = Literal["lead", "rates", "none"]
RATE_FF_CHOICES: tuple[RateFeedForward, ...] = ("lead", "rates", "none")


def build_machine(mission: Mission, kind: str | None = None) -> ModeMachine:
    """The mode machine and its controllers (`kind`, default the mission's controller.type),
    both with the mission's nominal `CargoParams`. Bad gains raise MissionError. The numba
    kernels of the laws, of the MAVLink boundary and of the trajectories are compiled (or
    loaded from numba's cache) here, once per process, so that a flight's first control step
    does not wait for them; loading a mission does not pay it."""
    kind = kind or mission.controller.type
    try:
        controllers = make_controller_set(kind, mission.params, mission.controller.gains_for(kind) or None)
    except (GainsError, ValueError) as exc:
        raise MissionError(mission.source, None, "controller", str(exc)) from None
    warm_up()
    boundary.warm_up()
    trajectories.warm_up()
    return ModeMachine(mission, controllers, mission.params)


def thrust_mapper(mission: Mission, thr_hover: float | None = None) -> ThrustMapper:
    """Newtons → normalised thrust anchored at `thr_hover`, else the mission's
    `link.mpc_thr_hover`, else the nominal vehicle's hover thrust (fly re-anchors it at the
    autopilot's MPC_THR_HOVER once read)."""
    if thr_hover is None:
        thr_hover = mission.link.mpc_thr_hover
    if thr_hover is None:
        thr_hover = float(mission.vehicle.hover_thrust_norm)
    return ThrustMapper(mission.params.m_v_kg, float(thr_hover), mission.params.g_m_s2)


class StepOutput(NamedTuple):
    """One mission step's output (a NamedTuple, built every control step: see ModeStep)."""

    mode_step: ModeStep  # mode, reference, Command (ENU/FLU, newtons), done/aborted
    # what goes on the wire (NED/FRD, normalised thrust); None from a step built without the wire
    # (`MissionStep(wire=False)`: the offline torque path flies the Command itself)
    setpoint: AttitudeTargetNedFrd | None
    transitions: tuple[Transition, ...]  # the mode changes this step made


_step_output = from_fields(StepOutput)


class MissionStep:
    """One control step of a mission; see the module docstring. `mapper` and `lead_gains` may
    be replaced before the first step (fly reads MPC_THR_HOVER and MC_*_P from the autopilot).
    With `wire=False` no setpoint is made (StepOutput.setpoint None): for the paper's torque-level
    path offline, whose plant takes the Command's thrust and torque and no attitude setpoint (the
    boundary was ~7 % of that path's step)."""

    def __init__(
        self,
        machine: ModeMachine,
        mapper: ThrustMapper,
        *,
        rate_ff: RateFeedForward = "lead",
        lead_gains: Vec3 | None = None,
        wire: bool = True,
    ) -> None:
        if rate_ff not in RATE_FF_CHOICES:
            raise ValueError(f"rate_ff must be one of {RATE_FF_CHOICES}, got {rate_ff!r}")
        self.machine = machine
        self.mapper = mapper
        self.rate_ff: RateFeedForward = rate_ff
        self.lead_gains = lead_gains
        self._lead: SetpointRateLead | None = None
        self._n_transitions = 0
        self.wire = wire

    def step(self, state: CargoState) -> StepOutput:
        machine = self.machine
        ms = machine.step(state)
        sp = self._setpoint(ms.command, state.t_s) if self.wire else None
        # the transitions list only grows: slice it only when it did
        n = len(machine.transitions)
        if n == self._n_transitions:
            return _step_output((ms, sp, ()))
        new = tuple(machine.transitions[self._n_transitions:])
        self._n_transitions = n
        return _step_output((ms, sp, new))

    @property
    def lead(self) -> SetpointRateLead | None:
        """The lead the next step's setpoint goes through when it is the last step's (same gains,
        rate_ff "lead"), else None (the next step makes it, or flies without one)."""
        lead = self._lead
        if lead is None or lead.att_p_gains is not self.lead_gains or self.rate_ff != "lead":
            return None
        return lead

    def _setpoint(self, cmd: Command, t_s: float) -> AttitudeTargetNedFrd:
        lead = self.lead
        if lead is None:
            # not the lead of the last step (first step, or gains or rate_ff replaced)
            lead = self._lead
            if self.rate_ff == "lead" and self.lead_gains is not None:
                if lead is None or lead.att_p_gains != self.lead_gains:
                    lead = self._lead = SetpointRateLead(self.lead_gains)
            else:
                lead = None
        if lead is not None:
            # the lead, the frames and the thrust map in one compiled call
            return lead.setpoint(cmd.quat_wxyz, t_s, cmd.thrust_n, self.mapper)
        return attitude_target(cmd.quat_wxyz, cmd.thrust_n, cmd.body_rate_ff_flu_rad_s, self.mapper,
                               self.rate_ff == "rates")
