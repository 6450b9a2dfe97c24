"""The state one `OffboardApp` carries through a flight (companion.app.offboard), in one base
class so that the parts of the app (control_loop, flight_sequence, exit_paths, flight_stats) see
the same attributes: the backend, intake, failsafe monitor, mapper, control-loop state, the
result and the stats samples, and `_finish` (the one way a result is set).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from companion.app.failsafe import FailsafeMonitor, Trip
from companion.app.link_setup import LinkSetupReport, RateMeter
from companion.app.options import FlyOptions, FlyResult
from companion.flight.modes import ModeMachine
from companion.flight.step import MissionStep, thrust_mapper
from companion.link import boundary
from companion.link.backend import Backend, VehicleStatus
from companion.link.intake import LoadChecks, StateIntake
from companion.link.tlog import TlogWriter
from companion.mission.schema import Mission
from companion.model.state import CargoParams

if TYPE_CHECKING:
    from companion.logs.runlog import RunLog

# the app's one logger, as before the split (`companion fly` quiets it without --verbose)
log = logging.getLogger("companion.app.offboard")


class AppState:
    def __init__(
        self,
        mission: Mission,
        backend: Backend,
        options: FlyOptions,
        *,
        progress: Callable[[str], None] | None = None,
        machine: ModeMachine | None = None,
        runlog: RunLog | None = None,
        tlog: TlogWriter | None = None,
    ) -> None:
        self.mission = mission
        self.backend = backend
        self.opts = options
        self.progress = progress or (lambda line: log.info("%s", line))
        self.params: CargoParams = mission.params
        self.machine = machine  # built from the mission in run() when None
        self.stepper: MissionStep | None = None  # the one mission step (companion.flight.step)
        self.runlog = runlog
        self.tlog = tlog
        sign = mission.link.signing
        self.intake = StateIntake(
            vehicle_sysid=backend.vehicle_sysid,
            vehicle_compid=backend.vehicle_compid,
            load_compid=mission.link.load_compid,
            # with signing required the backend already dropped unsigned frames; the intake
            # checks again for the load, whose source may be a read-only extra sender
            load_checks=LoadChecks(
                cable_length_m=mission.params.cable_length_m, require_signed=sign is not None and sign.require
            ),
        )
        self.failsafe_cfg = mission.failsafes
        self.monitor = FailsafeMonitor(self.failsafe_cfg)
        self.lead_gains: tuple[float, float, float] | None = None
        self.link_setup: LinkSetupReport | None = None  # telemetry rates and parameters read
        self.rate_meter = RateMeter(backend.vehicle_sysid)
        self.mapper = thrust_mapper(mission, options.thr_hover_default)
        self.hover_source = (
            "configuration" if options.thr_hover_default is not None
            else "mission link.mpc_thr_hover" if mission.link.mpc_thr_hover is not None
            else "vehicle model"
        )
        self._streamed = False  # setpoints have gone out: every exit commands the vehicle
        self.period_s = 1.0 / options.rate_hz
        # control-loop state
        self.phase = "idle"  # idle | prestream | mission | stopped
        self.lockstep = False
        self._trigger = asyncio.Event()
        self._trigger_pending = False  # a control step is due (run at the end of the datagram)
        self._tick = asyncio.Event()  # set (and replaced) on every control trigger
        self._trigger_t_rx = 0.0
        self._trigger_src = "attitude"  # becomes "vehicle_odometry" once the vehicle sends ODOMETRY
        self._system_time_ms: int | None = None
        self._last_step_t_s = -math.inf
        self._last_sp: boundary.AttitudeTargetNedFrd | None = None
        self._last_sp_ms = 0
        self._t0_mission_s: float | None = None
        self._t_last_mission_s = 0.0  # the vehicle time of the last mission step
        self._mission_steps = 0
        self._prestream_started: float | None = None
        self._finished = asyncio.Event()
        self._result: FlyResult | None = None
        self._interrupt_reason: str | None = None
        self._trip: Trip | None = None
        self._mode_lost: VehicleStatus | None = None
        self._last_mode = ""
        self._n_transitions = 0
        self._sat_warn_t = -math.inf
        self._tasks: dict[str, asyncio.Task[Any]] = {}
        # stats
        self.latencies_us: list[float] = []
        self.setpoint_times: list[float] = []
        self.mission_sp_times: list[float] = []
        self.send_done_us: list[float] = []  # async backends: trigger → the library call returned
        self.compute_us: list[float] = []  # step start → setpoint sent (mode machine + controller + encode)
        self.missed_cycles = 0
        self.steps = 0
        self.t_trip_mono: float | None = None
        self.trip_silence_s: float | None = None
        self.t_last_rx_mono = 0.0
        self.vehicle_after_exit: list[dict[str, Any]] = []  # what the vehicle did after we stopped

    def _finish(self, completed: bool, code: int, reason: str) -> None:
        if self._result is None:
            self._result = FlyResult(completed, code, reason)
            self._finished.set()

