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
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import itertools
import logging
import math
import signal
import statistics
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from companion.app.failsafe import FailsafeMonitor, Trip
from companion.app.link_setup import (
    ATTITUDE_QUATERNION,
    LOCAL_POSITION_NED,
    ODOMETRY,
    PARAM_TRIES,
    LinkSetupReport,
    RateMeter,
    StreamCheck,
    assume,
    failed_streams,
    read_param_with_backoff,
    sleep_bounded,
    verify_telemetry_rates,
)
from companion.app.options import (
    EXIT_ABORTED,
    EXIT_COMPLETED,
    EXIT_ERROR,
    EXIT_FAILSAFE,
    EXIT_INTERRUPTED,
    EXIT_MODE_LOST,
    EXIT_USAGE,
    FlyError,
    FlyOptions,
    FlyResult,
)
from companion.flight.limits import tilt_deg
from companion.flight.modes import ModeMachine
from companion.flight.preflight import preflight_message, preflight_problems, preflight_warnings
from companion.flight.step import MissionStep, build_machine, thrust_mapper
from companion.link import boundary
from companion.link.backend import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    RESULT_NAMES,
    Backend,
    BackendError,
    VehicleStatus,
)
from companion.link.intake import StateIntake
from companion.link.tlog import TlogWriter
from companion.mission.schema import Mission
from companion.model.state import CargoParams, CargoState, Command

if TYPE_CHECKING:
    from companion.logs.runlog import RunLog

log = logging.getLogger(__name__)

# link_errors() entries that say why a vehicle's frames were dropped
LINK_REFUSALS = ("bad signature", "unsigned rejected", "replays rejected", "foreign datagrams")
PRESTREAM_S = 1.2  # PX4 wants ≥ 1 s of setpoints before OFFBOARD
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
            cable_length_m=mission.params.cable_length_m,
            # with signing required the backend already dropped unsigned frames; the intake
            # checks again for the load, whose source may be a read-only extra sender
            require_signed_load=sign is not None and sign.require,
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

    # --- finishing ---------------------------------------------------------------------------

    def _finish(self, completed: bool, code: int, reason: str) -> None:
        if self._result is None:
            self._result = FlyResult(completed, code, reason)
            self._finished.set()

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

    async def _control_loop(self) -> None:
        miss_s = 3.0 * self.period_s  # no telemetry for this long: a missed cycle
        check_s = min(miss_s, 0.03)  # staleness is checked at least this often
        t_last = time.monotonic()
        while True:
            try:
                async with asyncio.timeout(check_s):
                    await self._trigger.wait()
            except TimeoutError:
                if self.phase in ("prestream", "mission"):
                    self._check_staleness_now()
                    now = time.monotonic()
                    if now - t_last >= miss_s:
                        t_last = now
                        self.missed_cycles += 1
                        if self.phase in ("prestream", "mission") and self._last_sp is not None:
                            # keep the stream alive (not releasing a lockstep period)
                            self._send(self._last_sp, self._last_sp_ms + round(miss_s * 1000))
                continue
            t_last = time.monotonic()
            self._trigger.clear()
            if self._trigger_pending:  # not yet run by the backend's end-of-datagram hook
                self._trigger_pending = False
                self._control_once()

    def _on_batch_end(self) -> None:
        """The backend dispatched one received datagram: run the control step it triggered right
        here, in the receive task, instead of waking the control task (one event-loop pass
        less between the telemetry and the setpoint). The control task stays the watchdog."""
        if self._trigger_pending:
            self._trigger_pending = False
            self._control_once()

    def _control_once(self) -> None:
        self._tick.set()
        self._tick = asyncio.Event()
        keepalive = self.lockstep and self.phase == "idle"  # keep the lockstep clock running
        if self.phase not in ("prestream", "mission") and not keepalive:
            return
        state = self.intake.state()
        if state is None:
            if keepalive and self._system_time_ms is not None:
                self._send(self._neutral_setpoint(None), self._system_time_ms, force=True)
            return
        if keepalive:
            self._send(self._neutral_setpoint(state), self._system_time_ms or 0, force=True)
            return
        if self.lockstep:
            t_ms = self._system_time_ms if self._system_time_ms is not None else int(state.t_s * 1000)
        else:
            if state.t_s - self._last_step_t_s < 0.5 * self.period_s:
                return
            t_ms = round(state.t_s * 1000)
        self._last_step_t_s = state.t_s
        if self.phase == "prestream":
            self._send(self._neutral_setpoint(state), t_ms)
            return
        self._mission_step(state, t_ms)

    def _check_staleness_now(self) -> None:
        if self.phase != "mission":
            return
        trip = self.monitor.check_staleness(self.intake.staleness_s())
        if trip is not None:
            self._on_trip(trip)

    def _neutral_setpoint(self, state: CargoState | None) -> boundary.AttitudeTargetNedFrd:
        # level, current heading, zero thrust: what the vehicle sees before the mission starts
        w, x, y, z = state.uav_quat_wxyz if state is not None else (1.0, 0.0, 0.0, 0.0)
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        return boundary.attitude_target_from_command(Command(quat_wxyz=q, thrust_n=0.0), self.mapper)

    def _send(self, sp: boundary.AttitudeTargetNedFrd, t_ms: int, force: bool = False) -> None:
        if self.phase not in ("prestream", "mission") and not force:
            return
        send = getattr(self.backend, "send_attitude_target_nowait", None)
        if send is not None:
            send(sp, t_ms)
        else:
            task = asyncio.ensure_future(self.backend.send_attitude_target(sp, t_ms))
            task.add_done_callback(_log_task_error)
            if self.phase == "mission":
                t_trig = self._trigger_t_rx

                def done(_t: Any, t_trig: float = t_trig) -> None:
                    self.send_done_us.append((time.monotonic() - t_trig) * 1e6)

                task.add_done_callback(done)
        self._last_sp, self._last_sp_ms = sp, t_ms
        self.setpoint_times.append(time.monotonic())

    def _mission_step(self, state: CargoState, t_ms: int) -> None:
        from companion.logs.runlog import make_row

        assert self.stepper is not None  # built in run() before any setpoint
        t_start = time.monotonic()
        if self._t0_mission_s is None:
            self._t0_mission_s = state.t_s
        self._mission_steps += 1
        self._t_last_mission_s = state.t_s
        rel = dataclasses.replace(state, t_s=state.t_s - self._t0_mission_s)
        stale = self.intake.staleness_s()
        cable = self.intake.cable
        trip = self.monitor.check_staleness(stale)
        if trip is not None:
            self._on_trip(trip)
            return
        try:
            out = self.stepper.step(rel)
        except Exception as exc:  # a controller bug must not leave the vehicle commanded blindly
            log.exception("controller step failed")
            self._on_trip(Trip("controller", f"controller error: {type(exc).__name__}: {exc}", "hold"))
            return
        step, sp = out.mode_step, out.setpoint
        self._send(sp, t_ms)
        t_sent = time.monotonic()
        lat_us = (t_sent - self._trigger_t_rx) * 1e6
        self.latencies_us.append(lat_us)
        self.compute_us.append((t_sent - t_start) * 1e6)
        self.mission_sp_times.append(t_sent)
        self.steps += 1
        if sp.saturated and t_sent - self._sat_warn_t > 1.0:
            self._sat_warn_t = t_sent
            msg = (
                f"t={rel.t_s:.2f} s: thrust saturated: {step.command.thrust_n:.2f} N -> "
                f"{sp.thrust_norm_raw:.3f} normalised, clamped to {sp.thrust_norm:.3f}"
            )
            log.warning("%s", msg)
            self.progress(msg)
        for tr in out.transitions:
            if self.runlog is not None:
                self.runlog.transition(tr)
            self.progress(f"t={tr.t_s:6.2f} s  {tr.from_mode} -> {tr.to_mode}  ({tr.reason})")
        if self.runlog is not None:
            extra: dict[str, Any] = {
                "thrust_norm": sp.thrust_norm,
                "thrust_norm_raw": sp.thrust_norm_raw,
                "thrust_saturated": int(sp.saturated),
                "latency_us": round(lat_us, 1),
                "compute_us": round(self.compute_us[-1], 1),
                "stale_attitude_s": round(stale["attitude"], 4),
                "stale_load_s": round(stale["load"], 4),
                "tilt_deg": tilt_deg(rel.uav_quat_wxyz),
            }
            if cable is not None:
                extra.update(
                    cable_rate_filt_x=cable.rate_enu_1_s[0],
                    cable_rate_filt_y=cable.rate_enu_1_s[1],
                    cable_rate_filt_z=cable.rate_enu_1_s[2],
                )
            self.runlog.write_row(
                make_row(
                    rel.t_s,
                    step.mode,
                    rel,
                    step.reference,
                    step.command,
                    g_m_s2=self.params.g_m_s2,
                    extra=extra,
                )
            )
        # what this step kept alive (its CSV row and the summary's samples) leaves the collector's
        # generations at once (O(1)): collections then scan only one step's young objects, never
        # the flight's growing history (which cost 1-3 ms of CPU per gen-1 pass, in mid-step)
        gc.freeze()
        # an abort (a limit, tension lost, a guard's timeout) is flown by the mode machine's
        # recovery (Hover → SetDown → Release → Land) as in simulate; the flight ends when it is done
        if step.done:
            self.phase = "stopped"
            if step.aborted:
                self._finish(False, EXIT_ABORTED, f"mission aborted: {step.reason}")
            else:
                self._finish(True, EXIT_COMPLETED, step.reason or "mission completed")
        elif rel.t_s > self.opts.max_flight_s:
            self._on_trip(Trip("timeout", f"flight exceeded {self.opts.max_flight_s:.0f} s", "hold"))

    def _mode_name(self) -> str:
        return self.machine.mode if self.machine is not None else ""

    def _on_trip(self, trip: Trip) -> None:
        if self.phase == "stopped":
            return
        self.phase = "stopped"  # no further setpoint
        self._trip = trip
        self.t_trip_mono = time.monotonic()
        self.trip_silence_s = self.t_trip_mono - self.t_last_rx_mono  # since the last message in
        if self.machine is not None:
            with contextlib.suppress(Exception):
                self.machine.request_abort(f"failsafe: {trip.reason}")
        log.warning("failsafe %s: %s -> %s", trip.kind, trip.reason, trip.action)
        self.progress(f"FAILSAFE {trip.kind}: {trip.reason} -> {trip.action.upper()}")
        code = EXIT_ERROR if trip.kind == "controller" else EXIT_FAILSAFE
        self._finish(False, code, f"failsafe {trip.kind}: {trip.reason}")

    # --- the flight sequence -------------------------------------------------------------------

    async def _command_mode(self, main: int, sub: int, name: str) -> bool:
        """DO_SET_MODE with bounded retries, judged by the heartbeat."""

        def reached(s: VehicleStatus) -> bool:
            return s.main_mode == main and (main != PX4_MAIN_AUTO or s.sub_mode == sub)

        for attempt in range(1, self.opts.command_retries + 1):
            result = await self.backend.set_mode(main, sub, self.opts.command_timeout_s)
            if await self.backend.wait_status(reached, self.opts.command_timeout_s):
                return True
            now = self.backend.status.mode_name if self.backend.status else "?"
            self.progress(
                f"{name}: attempt {attempt}/{self.opts.command_retries}: "
                f"ACK {RESULT_NAMES.get(result, result)}, heartbeat still shows {now}"
            )
        return False

    async def _command_arm(self) -> bool:
        for attempt in range(1, self.opts.command_retries + 1):
            result = await self.backend.arm(True, self.opts.command_timeout_s)
            if await self.backend.wait_status(lambda s: s.armed, self.opts.command_timeout_s):
                return True
            hint = ""
            if self.backend.statustexts:
                hint = f" (last vehicle message: {self.backend.statustexts[-1]})"
            self.progress(
                f"arm: attempt {attempt}/{self.opts.command_retries}: "
                f"ACK {RESULT_NAMES.get(result, result)}{hint}"
            )
            if (
                result not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS)
                and attempt < self.opts.command_retries
            ):
                await self._periods(10)
        return False

    async def _periods(self, n: int) -> None:
        """Wait for n control triggers (bounded by n·3 periods of wall time each)."""
        for _ in range(n):
            ev = self._tick  # a fresh event per control iteration: never already set
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(3 * self.period_s):
                    await ev.wait()

    async def _wait_finished_or(self, coro: Any) -> Any:
        """Run `coro` unless the flight finishes (interrupt, failsafe) first."""
        task = asyncio.ensure_future(coro)
        fin = asyncio.ensure_future(self._finished.wait())
        try:
            done, _ = await asyncio.wait({task, fin}, return_when=asyncio.FIRST_COMPLETED)
            if task in done:
                return task.result()
            raise _Finished
        finally:
            for t in (task, fin):
                if not t.done():
                    t.cancel()
            with contextlib.suppress(asyncio.CancelledError, _Finished, Exception):
                await asyncio.gather(task, fin, return_exceptions=True)

    async def _sequence(self) -> None:
        try:
            await self._wait_finished_or(self._preflight())
            self.phase = "prestream"
            self._prestream_started = time.monotonic()
            self._streamed = True
            self.progress(f"streaming setpoints for {PRESTREAM_S:.1f} s before OFFBOARD")
            await self._wait_finished_or(self._stream_for(PRESTREAM_S))
            ok = await self._wait_finished_or(self._command_mode(PX4_MAIN_OFFBOARD, 0, "offboard"))
            if not ok:
                raise FlyError("vehicle refused OFFBOARD after retries (is the setpoint stream reaching it?)")
            self.progress("vehicle in OFFBOARD")
            ok = await self._wait_finished_or(self._command_arm())
            if not ok:
                raise FlyError("vehicle refused to arm after retries")
            self.progress("armed; mission starts")
            self._last_mode = ""
            self.phase = "mission"
            await self._finished.wait()
        except _Finished:
            pass
        except FlyError:
            # the sequence failed after setpoints went out (OFFBOARD granted, arming refused...):
            # never leave the vehicle in OFFBOARD with the stream stopped
            self.phase = "stopped"
            st = self.backend.status
            if self._streamed and st is not None and (st.offboard or st.armed):
                await self._safe_mode("hold")
            raise
        await self._wind_down()

    async def _stream_for(self, duration_s: float) -> None:
        """Stream for `duration_s` of the autopilot's clock (sim time in lockstep), wall-bounded."""
        st = self.intake.state()
        t_start = st.t_s if st is not None else 0.0
        wall_end = time.monotonic() + 3.0 * duration_s + 2.0
        while time.monotonic() < wall_end:
            st = self.intake.state()
            if st is not None and st.t_s - t_start >= duration_s:
                return
            await self._periods(1)
        raise FlyError(f"telemetry stalled while streaming setpoints for {duration_s:.1f} s")

    async def _preflight(self) -> None:
        b = self.backend
        self.progress("waiting for the vehicle's heartbeat")
        if not await b.wait_status(lambda s: True, self.opts.heartbeat_timeout_s):
            raise FlyError(
                f"no heartbeat from the vehicle within {self.opts.heartbeat_timeout_s:.0f} s"
                + _refusals(b.link_errors())
            )
        if getattr(b, "rx_signed_without_key", 0) and self.mission.link.signing is None:
            raise FlyError(
                "the vehicle signs its MAVLink messages and this run has no key, so it would "
                "refuse our commands: pass --signing-key FILE (or link.signing in the mission)",
                EXIT_USAGE,
            )
        st = b.status
        assert st is not None
        self.progress(
            f"vehicle found: sysid {b.vehicle_sysid}, mode {st.mode_name}, autopilot {st.autopilot}"
        )
        # identity: the bundled simulator exposes SIM_LOCKSTEP; anything else is treated as real
        setup = self.link_setup = LinkSetupReport()
        first_s = self.opts.command_timeout_s / 3.0  # then doubling, PARAM_TRIES rounds

        async def read(name: str, tries: int = PARAM_TRIES) -> float | None:
            return await read_param_with_backoff(b, name, setup, first_timeout_s=first_s, tries=tries)

        # identity (SIM_LOCKSTEP exists only on sitl-sim): fewer rounds, a real PX4 has none
        lockstep = await read("SIM_LOCKSTEP", tries=4)
        is_sim = lockstep is not None
        if not is_sim and not self.opts.real_hardware and not self.opts.bundled:
            raise FlyError(
                "the vehicle does not identify as sitl-sim: pass --real-hardware "
                "(or link.real_hardware: true) to fly a real autopilot",
                EXIT_USAGE,
            )
        self.lockstep = bool(lockstep) if lockstep is not None else False
        if self.lockstep and not getattr(b, "supports_lockstep", True):
            raise FlyError(
                f"the simulator runs in lockstep, which the {b.name} backend cannot drive "
                "(use --backend pymavlink, or run sitl-sim without --lockstep)",
                EXIT_USAGE,
            )
        if self.lockstep:
            hz = await read("SIM_LOCKSTEP_HZ")
            if hz is not None and abs(hz - self.opts.rate_hz) > 1e-6:
                self.progress(f"simulator lockstep at {hz:.0f} Hz; control rate follows it")
                self.opts.rate_hz = hz
                self.period_s = 1.0 / hz
            self.progress(f"simulator in lockstep at {self.opts.rate_hz:.0f} Hz")
            if self._system_time_ms is not None:
                self._trigger_pending = True
                self._trigger.set()  # release the period that is waiting for us
        hover = await read("MPC_THR_HOVER")
        if hover is not None and 0.0 < hover < 1.0:
            self.mapper = self.mapper.with_hover(hover)
            self.hover_source = "MPC_THR_HOVER from the autopilot"
        else:
            assume(setup, "MPC_THR_HOVER", f"hover thrust {self.mapper.thr_hover:.3f} ({self.hover_source})")
        self.progress(f"thrust: hover {self.mapper.thr_hover:.3f} normalised ({self.hover_source})")
        if self.opts.rate_ff == "lead":
            names = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
            gains = list(await asyncio.gather(*(read(n) for n in names)))
            if all(g is not None and g > 0.0 for g in gains):
                g0, g1, g2 = (float(g) for g in gains if g is not None)
                self.lead_gains = (g0, g1, g2)
                self.progress(
                    "body-rate feed-forward folded into the attitude setpoint (MC_ROLL_P/PITCH_P/YAW_P "
                    f"= {gains[0]:g}/{gains[1]:g}/{gains[2]:g})"
                )
            else:
                for n, g in zip(names, gains, strict=True):
                    if g is None:
                        assume(setup, n, "body-rate feed-forward off")
                self.progress(
                    "attitude gains MC_*_P not read after "
                    f"{max(setup.params[n].tries for n in names)} rounds: body-rate feed-forward OFF"
                )
        if self.stepper is not None:  # what the autopilot said reaches the one mission step
            self.stepper.mapper, self.stepper.lead_gains = self.mapper, self.lead_gains
        sim_load = await read("SIM_LOAD_COMPID") if is_sim else None
        if sim_load is not None and int(sim_load) != self.intake.load_compid:
            self.progress(
                f"load ODOMETRY: the simulator sends it from compid {int(sim_load)} "
                f"(mission link.load_compid {self.intake.load_compid}): using {int(sim_load)}"
            )
            self.intake.load_compid = int(sim_load)
        await self._verify_telemetry_rates()
        # in lockstep, bursts only start once the clock runs: our heartbeat started it
        if not await self._wait_telemetry(self.opts.telemetry_wait_s):
            stale = self.intake.staleness_s()
            missing = [k for k, v in stale.items() if not math.isfinite(v)]
            hint = ""
            if "load" in missing and self.intake.other_odometry_compids:
                hint = (
                    f"; ODOMETRY arrives from compid {sorted(self.intake.other_odometry_compids)}, "
                    f"the mission's link.load_compid is {self.intake.load_compid}"
                )
            raise FlyError(
                f"no healthy telemetry within {self.opts.telemetry_wait_s:.0f} s"
                + (f" (never received: {', '.join(missing)}{hint})" if missing else "")
            )
        self._checks()

    async def _verify_telemetry_rates(self) -> None:
        """Every state stream at the control rate, confirmed by what arrives (link_setup), or one
        line and no flight: a control loop that silently runs slower is not flown."""
        b, rate = self.backend, self.opts.rate_hz
        assert self.link_setup is not None
        state_ids = (ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY)
        streams = [StreamCheck(b.vehicle_compid, m, rate, optional=m == ODOMETRY) for m in state_ids]
        if self.intake.load_compid is not None:
            streams.append(StreamCheck(self.intake.load_compid, ODOMETRY, rate))
        self.link_setup.streams = streams
        await verify_telemetry_rates(
            b, self.rate_meter, streams, wait_samples=lambda t: sleep_bounded(t, self._tick)
        )
        bad = failed_streams(streams)
        if bad:
            raise FlyError(f"telemetry rate not reached: {bad}")
        self.progress(
            "telemetry rates confirmed: "
            + ", ".join(f"{s.name} {s.observed_hz:.0f} Hz (ACK {s.ack}, {s.tries} req)" for s in streams)
        )

    async def _wait_telemetry(self, timeout_s: float) -> bool:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        cfg = self.failsafe_cfg
        while loop.time() < deadline:
            stale = self.intake.staleness_s()
            if (
                self.intake.state() is not None
                and stale["attitude"] < cfg.telemetry_timeout_s
                and (stale["position"] < cfg.telemetry_timeout_s and stale["load"] < cfg.load_timeout_s)
            ):
                return True
            ev = self._tick
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(max(0.0, min(0.1, deadline - loop.time()))):
                    await ev.wait()
        return False

    def _checks(self) -> None:
        state = self.intake.state()
        assert state is not None
        problems, n_points = preflight_problems(state, self.mission, self.mapper)
        if problems:
            raise FlyError(preflight_message(problems), EXIT_USAGE)
        for warning in preflight_warnings(state, self.mission):
            self.progress(f"pre-flight warning: {warning}")
        cable = self.intake.cable
        weight_n = (self.params.m_v_kg + self.params.m_l_kg) * self.params.g_m_s2
        self.progress(
            "pre-flight checks passed: estimates valid, load state present"
            + (f" (cable {cable.length_m:.2f} m)" if cable else "")
            + f", mission path inside the geofence ({n_points} points)"
            f", max thrust {self.mapper.max_thrust_n:.1f} N"
            f" = {self.mapper.max_thrust_n / weight_n:.2f} x loaded weight"
        )

    async def _wind_down(self) -> None:
        """After the mission, a failsafe, a mode loss or an interrupt: leave the vehicle safe."""
        self.phase = "stopped"
        if self._mode_lost is not None:
            self.progress(f"vehicle left OFFBOARD (now {self._mode_lost.mode_name}): stopped commanding")
            return
        if self._interrupt_reason is not None and self._result is None:
            self._result = FlyResult(False, EXIT_INTERRUPTED, self._interrupt_reason)
            if await self._safe_mode("hold") and self.failsafe_cfg.on_interrupt == "land":
                await self._safe_mode("land")
            return
        res = self._result
        if res is None:
            return
        st = self.backend.status
        if self._trip is not None:
            await self._safe_mode(self._trip.action)
            await self._watch_vehicle(self.opts.failsafe_watch_s)
        elif self._streamed:
            # the mission ended (completed, or aborted after the mode machine's recovery), or the
            # sequence failed after setpoints went out: disarm on the ground, else PX4 Hold
            armed = st is not None and st.armed
            state = self.intake.state()
            on_ground = (
                state is not None and state.uav_pos_enu_m[2] < 0.15 and abs(state.uav_vel_enu_m_s[2]) < 0.2
            )
            if armed and on_ground:
                await self._disarm_on_ground()
            elif armed or not res.completed:
                await self._safe_mode("hold")

    async def _disarm_on_ground(self) -> bool:
        """Disarm after landing, re-sent until the heartbeat shows it (bounded by
        `safe_mode_budget_s`): PX4 denies it until its land detector agrees ("Disarming denied:
        not landed", ~1 s). Meanwhile the stream has stopped, so the vehicle is put in Land
        (never OFFBOARD without setpoints), where PX4 also disarms by itself once landed."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.opts.safe_mode_budget_s
        ok, attempts, land_sent = False, 0, False
        while not ok and loop.time() < deadline:
            attempts += 1
            await self.backend.arm(False, self.opts.command_timeout_s)
            ok = await self.backend.wait_status(lambda s: not s.armed, self.opts.command_timeout_s)
            st = self.backend.status
            if not ok and not land_sent and st is not None and st.offboard:
                land_sent = True
                await self.backend.set_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND, self.opts.command_timeout_s)
        self._record_vehicle(self.backend.status, "disarm requested")
        log.info("disarm: %d request(s), confirmed %s", attempts, ok)
        self.progress("landed: disarmed" if ok
                      else f"landed: disarm not confirmed within {self.opts.safe_mode_budget_s:.0f} s")
        return ok

    async def _safe_mode(self, action: str) -> bool:
        """Command Hold or Land and confirm it by heartbeat, re-sending until it holds or
        `safe_mode_budget_s` passes (a lost command, a blackout, is sent again). Land or
        disarmed also counts as safe when Hold was asked for (PX4's own failsafe may be ahead)."""
        sub = PX4_SUB_AUTO_LAND if action == "land" else PX4_SUB_AUTO_LOITER
        name = "Land" if action == "land" else "Hold"
        if self.backend.status is None:
            return False

        def safe(s: VehicleStatus) -> bool:
            if not s.armed and not s.offboard:
                return True
            return s.main_mode == PX4_MAIN_AUTO and s.sub_mode in (sub, PX4_SUB_AUTO_LAND)

        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.opts.safe_mode_budget_s
        attempt = 0
        ok = False
        while not ok and loop.time() < deadline:
            attempt += 1
            st = self.backend.status
            if st is not None and safe(st):
                ok = True
                break
            await self.backend.set_mode(PX4_MAIN_AUTO, sub, self.opts.command_timeout_s)
            remaining = max(0.0, deadline - loop.time())
            ok = await self.backend.wait_status(safe, min(self.opts.command_timeout_s, remaining))
        st = self.backend.status
        now = f"{st.mode_name}, {'armed' if st.armed else 'disarmed'}" if st is not None else "?"
        self._record_vehicle(st, f"{name} requested")
        if ok:
            self.progress(f"vehicle in {name} (heartbeat: {now}; {attempt} request(s))")
        else:
            self.progress(
                f"{name} not confirmed by the vehicle's heartbeat within "
                f"{self.opts.safe_mode_budget_s:.0f} s ({attempt} requests; last heartbeat: {now})"
            )
        return ok

    def _record_vehicle(self, st: VehicleStatus | None, why: str) -> None:
        """What the vehicle did after the companion stopped commanding (for summary.json)."""
        t0 = self.t_trip_mono if self.t_trip_mono is not None else time.monotonic()
        self.vehicle_after_exit.append({
            "t_s": round(time.monotonic() - t0, 3),
            "mode": st.mode_name if st is not None else None,
            "armed": st.armed if st is not None else None,
            "event": why,
        })

    async def _watch_vehicle(self, watch_s: float) -> None:
        """After a failsafe: keep listening for `watch_s` (bounded), logging every mode or arming
        change the vehicle makes on its own, until it is disarmed."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + watch_s
        st = self.backend.status
        if st is None:
            return
        last = (st.main_mode, st.sub_mode, st.armed)
        self.progress(f"listening to the vehicle for up to {watch_s:.0f} s (PX4's own failsafe may act)")
        while st is not None and st.armed:
            remaining = deadline - loop.time()
            if remaining <= 0:
                break
            seen = last

            def changed(s: VehicleStatus, seen: tuple[int, int, bool] = seen) -> bool:
                return (s.main_mode, s.sub_mode, s.armed) != seen

            if not await self.backend.wait_status(changed, remaining):
                break
            st = self.backend.status
            if st is None:
                break
            last = (st.main_mode, st.sub_mode, st.armed)
            self._record_vehicle(st, "vehicle changed")
            self.progress(f"vehicle on its own: now {st.mode_name}, {'armed' if st.armed else 'disarmed'}")
        st = self.backend.status
        if st is not None:
            self._record_vehicle(st, "stopped listening")
            armed = "armed" if st.armed else "disarmed"
            self.progress(f"vehicle when the companion left: {st.mode_name}, {armed}")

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

    def stats(self) -> dict[str, Any]:
        lat = sorted(self.latencies_us)
        out: dict[str, Any] = {
            "control_rate_hz": self.opts.rate_hz,
            "lockstep": self.lockstep,
            "steps": self.steps,
            "missed_cycles": self.missed_cycles,
            "setpoints_sent": self.backend.sent_setpoints,
            "thrust_saturations": self.mapper.saturation_count,
            "mpc_thr_hover": self.mapper.thr_hover,
            "thr_hover_source": self.hover_source,
            "intake_rejected": self.intake.rejected,
            "load_rejected": dict(self.intake.load_rejected),
        }
        if self.link_setup is not None:
            out["telemetry_rates"] = self.link_setup.as_dict()
        if lat:
            out["latency_us_median"] = statistics.median(lat)
            out["latency_us_p99"] = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
            if self.send_done_us:
                sd = sorted(self.send_done_us)
                out["send_done_us_median"] = statistics.median(sd)
                out["send_done_us_p99"] = sd[min(len(sd) - 1, int(0.99 * len(sd)))]
            comp = sorted(self.compute_us)
            out["compute_us_median"] = statistics.median(comp)
            out["compute_us_p99"] = comp[min(len(comp) - 1, int(0.99 * len(comp)))]
        sp = self.mission_sp_times
        if len(sp) > 10 and sp[-1] > sp[0]:
            out["achieved_rate_hz"] = (len(sp) - 1) / (sp[-1] - sp[0])  # wall clock, mission only
            gaps = [b - a for a, b in itertools.pairwise(sp)]
            out["max_gap_ms"] = max(gaps) * 1000
        if self.vehicle_after_exit:
            out["vehicle_after_exit"] = list(self.vehicle_after_exit)
        t0 = self._t0_mission_s
        if t0 is not None and self._mission_steps > 10 and self._t_last_mission_s > t0:
            # steps per second of the vehicle's clock: what the controller got, in real time
            # and in lockstep alike (achieved_rate_hz above is per wall second)
            out["control_rate_vehicle_hz"] = (self._mission_steps - 1) / (self._t_last_mission_s - t0)
        if self._trip is not None:
            out["failsafe"] = {
                "kind": self._trip.kind,
                "reason": self._trip.reason,
                "action": self._trip.action,
            }
        return out


def _refusals(errors: dict[str, int]) -> str:
    """What the link dropped, for the no-heartbeat line: a wrong key shows as bad signatures."""
    refused = {k: v for k, v in errors.items() if v and k in LINK_REFUSALS}
    if not refused:
        return ""
    hint = "; a different signing key?" if refused.get("bad signature") else ""
    return " (refused: " + ", ".join(f"{v} {k}" for k, v in refused.items()) + hint + ")"


class _Finished(Exception):
    """Internal: the flight finished (interrupt or failsafe) while a step was waiting."""


def _log_task_error(task: asyncio.Future[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("send failed: %s", task.exception())
