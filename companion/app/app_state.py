"""The state one flight of `companion fly` carries, passed explicitly to the parts of the app
(companion.app.offboard builds it; control_loop, flight_sequence, exit_paths and flight_stats
read and write it): typed dataclasses with public fields, grouped by who writes them.

- `ControlTrigger`: what the receive loop tells the control loop (a step is due, and when);
- `FlightOutcome`: how the flight ends (`finish`, the one way a result is set), why, and what
  the vehicle did after the companion stopped commanding;
- `StepSamples`: what the control loop measured, for the summary's statistics;
- `AppState`: the above with the mission, the backend, the intake, the failsafe monitor, the
  thrust mapping and the mission step, and the flight's phase.

No behaviour beyond `finish`, `due` and `stop`; no I/O. `OffboardApp.__init__` builds it.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from companion.app.failsafe import FailsafeMonitor, Trip
from companion.app.link_setup import LinkSetupReport, RateMeter
from companion.app.options import FlyOptions, FlyResult
from companion.flight.modes import ModeMachine
from companion.flight.step import MissionStep
from companion.link.backend import Backend, VehicleStatus
from companion.link.boundary import ThrustMapper
from companion.link.intake import StateIntake
from companion.mission.schema import Mission

if TYPE_CHECKING:
    from companion.logs.runlog import RunLog

# the app's one logger, shared by its parts (`companion fly` quiets it without --verbose)
log = logging.getLogger("companion.app.offboard")

# idle → prestream (neutral setpoints) → mission (the mission step) → stopped (nothing goes out)
Phase = Literal["idle", "prestream", "mission", "stopped"]
STREAMING: tuple[Phase, ...] = ("prestream", "mission")


@dataclass(slots=True)
class ControlTrigger:
    """Written by the receive loop, read by the control loop: a control step is due."""

    lockstep: bool = False  # the simulator's clock waits for our setpoints (set by the sequence)
    event: asyncio.Event = field(default_factory=asyncio.Event)  # wakes the control task
    pending: bool = False  # a control step is due (run at the end of the datagram)
    tick: asyncio.Event = field(default_factory=asyncio.Event)  # set (and replaced) on every step
    t_rx: float = 0.0  # receive time of the message that triggered the step (latency's start)
    src: str = "attitude"  # becomes "vehicle_odometry" once the vehicle sends ODOMETRY
    system_time_ms: int | None = None  # the vehicle's last SYSTEM_TIME (the lockstep period)

    def due(self) -> None:
        self.pending = True
        self.event.set()


@dataclass(slots=True)
class FlightOutcome:
    """How the flight ends. `finish` sets the result once; `finished` wakes the sequence."""

    finished: asyncio.Event = field(default_factory=asyncio.Event)
    result: FlyResult | None = None
    interrupt_reason: str | None = None
    trip: Trip | None = None
    mode_lost: VehicleStatus | None = None
    t_trip_mono: float | None = None  # when the companion stopped commanding
    trip_silence_s: float | None = None  # since the last message in, at the trip
    vehicle_after_exit: list[dict[str, Any]] = field(default_factory=list)  # for summary.json

    def finish(self, completed: bool, code: int, reason: str) -> None:
        if self.result is None:
            self.result = FlyResult(completed, code, reason)
            self.finished.set()


@dataclass(slots=True)
class StepSamples:
    """What the control loop measured (companion.app.flight_stats summarises it)."""

    latencies_us: list[float] = field(default_factory=list)  # trigger → setpoint sent
    setpoint_times: list[float] = field(default_factory=list)
    mission_sp_times: list[float] = field(default_factory=list)
    send_done_us: list[float] = field(default_factory=list)  # async backends: trigger → call returned
    compute_us: list[float] = field(default_factory=list)  # step start → setpoint sent
    missed_cycles: int = 0
    steps: int = 0  # mission steps whose setpoint went out
    mission_steps: int = 0  # mission steps begun (the vehicle-clock rate counts these)
    t0_mission_s: float | None = None  # the vehicle time of the first mission step
    t_last_mission_s: float = 0.0  # the vehicle time of the last mission step


@dataclass(slots=True)
class AppState:
    mission: Mission
    backend: Backend
    opts: FlyOptions
    progress: Callable[[str], None]
    intake: StateIntake
    monitor: FailsafeMonitor
    rate_meter: RateMeter
    mapper: ThrustMapper  # re-anchored at the autopilot's MPC_THR_HOVER by the sequence
    hover_source: str
    period_s: float
    machine: ModeMachine | None = None  # built from the mission in OffboardApp.run when None
    stepper: MissionStep | None = None  # the one mission step (companion.flight.step)
    runlog: RunLog | None = None
    lead_gains: tuple[float, float, float] | None = None  # MC_ROLL_P/PITCH_P/YAW_P, when read
    link_setup: LinkSetupReport | None = None  # telemetry rates and parameters read
    phase: Phase = "idle"
    streamed: bool = False  # setpoints have gone out: every exit commands the vehicle
    # an OFFBOARD request went out: the vehicle may be in OFFBOARD whatever the last heartbeat
    # said (the one that would show it may have been lost), so a failed sequence commands Hold
    offboard_requested: bool = False
    t_last_rx_mono: float = 0.0
    trigger: ControlTrigger = field(default_factory=ControlTrigger)
    outcome: FlightOutcome = field(default_factory=FlightOutcome)
    samples: StepSamples = field(default_factory=StepSamples)
    tasks: dict[str, asyncio.Task[Any]] = field(default_factory=dict)

    @property
    def streaming(self) -> bool:
        return self.phase in STREAMING

    def stop(self) -> None:
        """No further setpoint leaves."""
        self.phase = "stopped"

