"""The asyncio offboard app behind `companion fly`: fly a mission over MAVLink.

One `OffboardApp` owns one backend (pymavlink or MAVSDK), the state intake, the failsafe
monitor, the mode machine with the same controllers as `companion simulate`, and the logs
(.tlog, run.csv, summary.json). Its long-lived loops run in one `asyncio.TaskGroup` with named
tasks:

- `mavlink-rx`     the backend's receive loop → intake, heartbeat status, STATUSTEXT;
- `gcs-heartbeat`  the companion's own HEARTBEAT (GCS type 6) at 1 Hz;
- `control`        one control step per telemetry period (see below), setpoints out;
- `link-health`    a progress line about the link every `health_interval_s`;
- `sequence`       the flight: heartbeat → healthy telemetry → pre-flight checks → setpoints
                   streamed ≥ 1 s → OFFBOARD → arm → mission → Hold/Land/disarm.

Control timing: a step is triggered by telemetry, never by a fixed sleep. Against a lockstep
simulator (parameter SIM_LOCKSTEP = 1, docs/lockstep.md) the trigger is the end-of-burst
SYSTEM_TIME and the setpoint carries its time_boot_ms (which releases the period); otherwise
the trigger is the vehicle's state message, rate-limited to the control rate by sample time. A
period with no telemetry for 3 periods counts as a missed cycle and re-sends the last setpoint;
the failsafes decide when that becomes a loss of link.

Failsafes (companion.app.failsafe) stop the controller and streaming at once and command Hold or
Land; leaving OFFBOARD by another client stops commanding at once (no mode command is sent:
somebody else is in charge); SIGINT/SIGTERM (or `request_interrupt`) → Hold, then the
mission's `on_interrupt` choice. Logs are flushed every ≤ 0.1 s and closed on every exit path.

No printing: progress lines go to the `progress` callback (the CLI prints them) and `logging`.

`OffboardApp` (here: the receive-loop callbacks, heartbeat and link-health tasks, interrupts,
`run`) is assembled from its parts: `app_state` (the state and `_finish`), `control_loop` (the
control task and the mission step), `flight_sequence` (the sequence task, pre-flight),
`exit_paths` (Hold/Land/disarm confirmed, the vehicle watched after a failsafe), `flight_stats`
(the summary's statistics).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import signal
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from companion.app.control_loop import ControlLoop
from companion.app.flight_sequence import FlightSequence
from companion.app.flight_stats import FlightStats
from companion.app.options import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_MODE_LOST,
    FlyError,
    FlyOptions,
    FlyResult,
)
from companion.flight.modes import ModeMachine
from companion.flight.step import MissionStep, build_machine
from companion.link.backend import Backend, BackendError, VehicleStatus
from companion.link.tlog import TlogWriter
from companion.mission.schema import Mission

if TYPE_CHECKING:
    from companion.logs.runlog import RunLog

log = logging.getLogger(__name__)

EXTRA_COLUMNS = (
    "thrust_norm",
    "thrust_norm_raw",
    "thrust_saturated",
    "latency_us",
    "compute_us",
    "stale_attitude_s",
    "stale_load_s",
    "cable_rate_filt_x",
    "cable_rate_filt_y",
    "cable_rate_filt_z",
    "tilt_deg",
)


# --- the app -----------------------------------------------------------------------------------


class OffboardApp(ControlLoop, FlightSequence, FlightStats):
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
        super().__init__(
            mission, backend, options, progress=progress, machine=machine, runlog=runlog, tlog=tlog
        )
        backend.on_message = self._on_message
        backend.on_statustext = self._on_statustext
        backend.on_batch_end = self._on_batch_end

    # --- callbacks from the receive loop -----------------------------------------------------

    def _on_message(self, msg: Any, t_rx: float) -> None:
        self.t_last_rx_mono = t_rx
        if self.rate_meter.active:
            self.rate_meter.feed(msg)
        src = self.intake.handle(msg, t_rx)
        kind = msg.get_type()
        if kind == "SYSTEM_TIME" and msg.get_srcComponent() == self.backend.vehicle_compid:
            self._system_time_ms = int(msg.time_boot_ms)
            if self.lockstep:
                self._trigger_t_rx = t_rx
                self._trigger_pending = True
                self._trigger.set()
        elif not self.lockstep and src in ("vehicle_odometry", "attitude"):
            if src == "vehicle_odometry":
                self._trigger_src = src
            if src == self._trigger_src:
                self._trigger_t_rx = t_rx
                self._trigger_pending = True
                self._trigger.set()
        if kind == "HEARTBEAT" and self.phase == "mission":
            st = self.backend.status
            if st is not None and not st.offboard and self._mode_lost is None:
                self._on_mode_lost(st)

    def _on_statustext(self, severity: int, text: str) -> None:
        self.progress(f"vehicle: {text}")

    def _on_mode_lost(self, st: VehicleStatus) -> None:
        # stop commanding *now*: no further setpoint leaves after this heartbeat
        self.phase = "stopped"
        self._mode_lost = st
        log.warning("vehicle left OFFBOARD (now %s): stopped commanding", st.mode_name)
        self.t_trip_mono = time.monotonic()
        if self.machine is not None:
            with contextlib.suppress(Exception):
                self.machine.request_abort(f"vehicle left OFFBOARD (now {st.mode_name})")
        self._finish(
            False,
            EXIT_MODE_LOST,
            f"vehicle switched to {st.mode_name} by another client or the pilot: stopped commanding",
        )

    def request_interrupt(self, reason: str = "interrupted") -> None:
        """SIGINT/SIGTERM: graceful stop (Hold, then the mission's on_interrupt choice)."""
        if self._interrupt_reason is None:
            self._interrupt_reason = reason
            self.progress(f"{reason}: stopping the controller, commanding Hold (again to leave at once)")
            self._finished.set()
            return
        # a second interrupt: do not wait for the vehicle to confirm Hold/Land
        self.phase = "stopped"
        self._result = FlyResult(False, EXIT_INTERRUPTED, f"{reason} twice: left without waiting for Hold")
        self._finished.set()
        self.progress("second interrupt: leaving without waiting for the vehicle")
        seq = self._tasks.get("sequence")
        if seq is not None and not seq.done():
            seq.cancel()

    # --- tasks -------------------------------------------------------------------------------

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        t_next = loop.time()
        while True:
            await self.backend.send_heartbeat()
            t_next += 1.0
            await asyncio.sleep(max(0.0, t_next - loop.time()))  # a 1 Hz timer, not a wait

    async def _health_loop(self) -> None:
        loop = asyncio.get_running_loop()
        t_next = loop.time() + self.opts.health_interval_s
        last_counts = dict(self.intake.counts)
        last_sp = self.backend.sent_setpoints
        while True:
            await asyncio.sleep(max(0.0, t_next - loop.time()))
            t_next += self.opts.health_interval_s
            dt = self.opts.health_interval_s
            counts = dict(self.intake.counts)
            rates = {k: (counts[k] - last_counts.get(k, 0)) / dt for k in counts}
            sp_rate = (self.backend.sent_setpoints - last_sp) / dt
            last_counts, last_sp = counts, self.backend.sent_setpoints
            st = self.backend.status
            mode = st.mode_name if st is not None else "?"
            armed = "armed" if st is not None and st.armed else "disarmed"
            self.progress(
                f"link: state updates attitude {rates['attitude']:.0f}/s, "
                f"position {rates['position']:.0f}/s, load {rates['load']:.0f}/s, "
                f"setpoints {sp_rate:.0f} Hz, heartbeat age {self.backend.heartbeat_age_s():.1f} s, "
                f"vehicle {mode} {armed}"
                + "".join(f", {k} {v}" for k, v in self.backend.link_errors().items() if v)
            )

    # --- entry ---------------------------------------------------------------------------------

    async def run(self) -> FlyResult:
        loop = asyncio.get_running_loop()
        installed: list[signal.Signals] = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self.request_interrupt, f"{signal.Signals(sig).name} received")
                installed.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
        error: FlyError | None = None
        # Everything alive now (imports, the mission, the controllers, a bundled simulator) is
        # moved out of the garbage collector's generations for the flight: otherwise its older
        # collections scan it all, pauses of 1-7 ms in the middle of control steps (measured
        # with gc.callbacks during benchmarks/bench_fly.py). Reference counting still frees.
        gc.collect()
        gc.freeze()
        try:
            if self.machine is None:
                self.machine = build_machine(self.mission)
            self.stepper = MissionStep(
                self.machine, self.mapper, rate_ff=self.opts.rate_ff, lead_gains=self.lead_gains
            )
            try:
                async with asyncio.TaskGroup() as tg:
                    for name, coro in (
                        ("mavlink-rx", self.backend.run()),
                        ("gcs-heartbeat", self._heartbeat_loop()),
                        ("control", self._control_loop()),
                        ("link-health", self._health_loop()),
                    ):
                        self._tasks[name] = tg.create_task(coro, name=name)
                    seq = tg.create_task(self._sequence(), name="sequence")
                    self._tasks["sequence"] = seq
                    seq.add_done_callback(lambda _t: self._cancel_services())
            except* FlyError as eg:
                first = eg.exceptions[0]
                error = first if isinstance(first, FlyError) else FlyError(str(first))
            except* BackendError as eg:
                error = FlyError(str(eg.exceptions[0]))
        finally:
            gc.unfreeze()
            for sig in installed:
                loop.remove_signal_handler(sig)
        if error is not None:
            self.phase = "stopped"
            self._result = FlyResult(False, error.exit_code, str(error))
        res = self._result or FlyResult(False, EXIT_ERROR, "flight ended without a result")
        res.stats = self.stats()
        return res

    def _cancel_services(self) -> None:
        for name, t in self._tasks.items():
            if name != "sequence":
                t.cancel()
