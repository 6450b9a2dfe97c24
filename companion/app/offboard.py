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
`run`) owns one `AppState` (companion.app.app_state) and passes it explicitly to its parts:
`ControlLoop` (companion.app.control_loop: the control task and the mission step),
`run_sequence` (companion.app.flight_sequence: the sequence task, pre-flight), the exit paths
(companion.app.exit_paths: Hold/Land/disarm confirmed, the vehicle watched after a failsafe)
and `flight_stats` (companion.app.flight_stats: the summary's statistics).
"""

from __future__ import annotations

import asyncio
import gc
import signal
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from companion.app.app_state import AppState, log
from companion.app.control_loop import ControlLoop, abort_machine
from companion.app.failsafe import FailsafeMonitor
from companion.app.flight_sequence import run_sequence
from companion.app.flight_stats import flight_stats
from companion.app.link_setup import RateMeter
from companion.app.options import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_MODE_LOST,
    FlyError,
    FlyOptions,
    FlyResult,
)
from companion.flight.modes import ModeMachine
from companion.flight.step import MissionStep, build_machine, thrust_mapper
from companion.link.backend import Backend, BackendError, VehicleStatus
from companion.link.intake import LoadChecks, StateIntake
from companion.mission.schema import Mission

if TYPE_CHECKING:
    from companion.logs.runlog import RunLog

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


class OffboardApp:
    """One flight. `state` (an `AppState`) is everything the parts share, and what a caller of
    `run_fly(on_app=...)` or a test inspects; `control` is the control loop."""

    def __init__(
        self,
        mission: Mission,
        backend: Backend,
        options: FlyOptions,
        *,
        progress: Callable[[str], None] | None = None,
        machine: ModeMachine | None = None,
        runlog: RunLog | None = None,
    ) -> None:
        sign = mission.link.signing
        intake = StateIntake(
            vehicle_sysid=backend.vehicle_sysid,
            vehicle_compid=backend.vehicle_compid,
            load_compid=mission.link.load_compid,
            # with signing required the backend already dropped unsigned frames; the intake
            # checks again for the load, whose source may be a read-only extra sender
            load_checks=LoadChecks(
                cable_length_m=mission.params.cable_length_m, require_signed=sign is not None and sign.require
            ),
        )
        # the thrust curve's anchor until the autopilot's MPC_THR_HOVER is read
        hover_source = (
            "configuration" if options.thr_hover_default is not None
            else "mission link.mpc_thr_hover" if mission.link.mpc_thr_hover is not None
            else "vehicle model"
        )
        self.state = AppState(
            mission=mission,
            backend=backend,
            opts=options,
            progress=progress or (lambda line: log.info("%s", line)),
            intake=intake,
            monitor=FailsafeMonitor(mission.failsafes),
            rate_meter=RateMeter(backend.vehicle_sysid),
            mapper=thrust_mapper(mission, options.thr_hover_default),
            hover_source=hover_source,
            period_s=1.0 / options.rate_hz,
            machine=machine,
            runlog=runlog,
        )
        self.control = ControlLoop(self.state)
        backend.on_message = self._on_message
        backend.on_statustext = self._on_statustext
        backend.on_batch_end = self.control.on_batch_end

    # --- callbacks from the receive loop -----------------------------------------------------

    def _on_message(self, msg: Any, t_rx: float) -> None:
        app, trig = self.state, self.state.trigger
        app.t_last_rx_mono = t_rx
        if app.rate_meter.active:
            app.rate_meter.feed(msg)
        src = app.intake.handle(msg, t_rx)
        kind = msg.get_type()
        if kind == "SYSTEM_TIME" and msg.get_srcComponent() == app.backend.vehicle_compid:
            trig.system_time_ms = int(msg.time_boot_ms)
            if trig.lockstep:
                trig.t_rx = t_rx
                trig.due()
        elif not trig.lockstep and src in ("vehicle_odometry", "attitude"):
            if src == "vehicle_odometry":
                trig.src = src
            if src == trig.src:
                trig.t_rx = t_rx
                trig.due()
        if kind == "HEARTBEAT" and app.phase == "mission":
            st = app.backend.status
            if st is not None and not st.offboard and app.outcome.mode_lost is None:
                self._on_mode_lost(st)

    def _on_statustext(self, severity: int, text: str) -> None:
        self.state.progress(f"vehicle: {text}")

    def _on_mode_lost(self, st: VehicleStatus) -> None:
        # stop commanding *now*: no further setpoint leaves after this heartbeat
        app = self.state
        app.stop()
        app.outcome.mode_lost = st
        log.warning("vehicle left OFFBOARD (now %s): stopped commanding", st.mode_name)
        app.outcome.t_trip_mono = time.monotonic()
        abort_machine(app, f"vehicle left OFFBOARD (now {st.mode_name})")
        app.outcome.finish(
            False,
            EXIT_MODE_LOST,
            f"vehicle switched to {st.mode_name} by another client or the pilot: stopped commanding",
        )

    def request_interrupt(self, reason: str = "interrupted") -> None:
        """SIGINT/SIGTERM: graceful stop (Hold, then the mission's on_interrupt choice)."""
        app, outcome = self.state, self.state.outcome
        if outcome.interrupt_reason is None:
            outcome.interrupt_reason = reason
            app.progress(f"{reason}: stopping the controller, commanding Hold (again to leave at once)")
            outcome.finished.set()
            return
        # a second interrupt: do not wait for the vehicle to confirm Hold/Land
        app.stop()
        outcome.result = FlyResult(False, EXIT_INTERRUPTED, f"{reason} twice: left without waiting for Hold")
        outcome.finished.set()
        app.progress("second interrupt: leaving without waiting for the vehicle")
        seq = app.tasks.get("sequence")
        if seq is not None and not seq.done():
            seq.cancel()

    # --- tasks -------------------------------------------------------------------------------

    async def _heartbeat_loop(self) -> None:
        loop = asyncio.get_running_loop()
        t_next = loop.time()
        while True:
            await self.state.backend.send_heartbeat()
            t_next += 1.0
            await asyncio.sleep(max(0.0, t_next - loop.time()))  # a 1 Hz timer, not a wait

    async def _health_loop(self) -> None:
        app, b = self.state, self.state.backend
        loop = asyncio.get_running_loop()
        dt = app.opts.health_interval_s
        t_next = loop.time() + dt
        last_counts = dict(app.intake.counts)
        last_sp = b.sent_setpoints
        while True:
            await asyncio.sleep(max(0.0, t_next - loop.time()))
            t_next += dt
            counts = dict(app.intake.counts)
            rates = {k: (counts[k] - last_counts.get(k, 0)) / dt for k in counts}
            sp_rate = (b.sent_setpoints - last_sp) / dt
            last_counts, last_sp = counts, b.sent_setpoints
            st = b.status
            mode = st.mode_name if st is not None else "?"
            armed = "armed" if st is not None and st.armed else "disarmed"
            app.progress(
                f"link: state updates attitude {rates['attitude']:.0f}/s, "
                f"position {rates['position']:.0f}/s, load {rates['load']:.0f}/s, "
                f"setpoints {sp_rate:.0f} Hz, heartbeat age {b.heartbeat_age_s():.1f} s, "
                f"vehicle {mode} {armed}"
                + "".join(f", {k} {v}" for k, v in b.link_errors().items() if v)
            )

    # --- entry ---------------------------------------------------------------------------------

    async def run(self) -> FlyResult:
        app = self.state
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
            if app.machine is None:
                t_build = time.perf_counter()
                app.machine = build_machine(app.mission)
                t_build = time.perf_counter() - t_build
                if t_build > 2.0:  # numba compiled the kernels: say why the start took that long
                    app.progress(f"control kernels compiled in {t_build:.1f} s (numba, the first run "
                                 "on this machine; cached from now on)")
            app.stepper = MissionStep(
                app.machine, app.mapper, rate_ff=app.opts.rate_ff, lead_gains=app.lead_gains
            )
            try:
                async with asyncio.TaskGroup() as tg:
                    for name, coro in (
                        ("mavlink-rx", app.backend.run()),
                        ("gcs-heartbeat", self._heartbeat_loop()),
                        ("control", self.control.run()),
                        ("link-health", self._health_loop()),
                    ):
                        app.tasks[name] = tg.create_task(coro, name=name)
                    seq = tg.create_task(run_sequence(app), name="sequence")
                    app.tasks["sequence"] = seq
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
            app.stop()
            app.outcome.result = FlyResult(False, error.exit_code, str(error))
        res = app.outcome.result or FlyResult(False, EXIT_ERROR, "flight ended without a result")
        res.stats = flight_stats(app)
        return res

    def _cancel_services(self) -> None:
        for name, t in self.state.tasks.items():
            if name != "sequence":
                t.cancel()
