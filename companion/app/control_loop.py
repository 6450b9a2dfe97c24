"""The control loop of the offboard app: one mission step per telemetry trigger, setpoints out.

`ControlLoop.run` is the `control` task (the watchdog: a missed cycle re-sends the last
setpoint); `on_batch_end` runs the step the receive loop triggered at the end of its datagram;
`mission_step` runs the one mission step (mode machine, controller, boundary), logs the row and
ends the flight when the mission is done; `on_trip` stops the stream on a failsafe. Everything
it shares with the rest of the app is in the `AppState` it is given; what only it needs (the
last setpoint, the last step's time) it keeps itself. Timing rules: companion.app.offboard.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import math
import time
from typing import Any

from companion.app.app_state import AppState, log
from companion.app.failsafe import Trip
from companion.app.options import EXIT_ABORTED, EXIT_COMPLETED, EXIT_ERROR, EXIT_FAILSAFE
from companion.flight.limits import tilt_deg
from companion.link import boundary
from companion.model.state import CargoState, Command


class ControlLoop:
    def __init__(self, state: AppState) -> None:
        self.state = state
        self.last_sp: boundary.AttitudeTargetNedFrd | None = None
        self.last_sp_ms = 0
        self.last_step_t_s = -math.inf
        self.sat_warn_t = -math.inf  # the last thrust-saturation warning (wall clock)

    async def run(self) -> None:
        app, trig = self.state, self.state.trigger
        miss_s = 3.0 * app.period_s  # no telemetry for this long: a missed cycle
        check_s = min(miss_s, 0.03)  # staleness is checked at least this often
        t_last = time.monotonic()
        while True:
            try:
                async with asyncio.timeout(check_s):
                    await trig.event.wait()
            except TimeoutError:
                if app.streaming:
                    self.check_staleness_now()
                    now = time.monotonic()
                    if now - t_last >= miss_s:
                        t_last = now
                        app.samples.missed_cycles += 1
                        if app.streaming and self.last_sp is not None:
                            # keep the stream alive (not releasing a lockstep period)
                            self.send(self.last_sp, self.last_sp_ms + round(miss_s * 1000))
                continue
            t_last = time.monotonic()
            trig.event.clear()
            if trig.pending:  # not yet run by the backend's end-of-datagram hook
                trig.pending = False
                self.control_once()

    def on_batch_end(self) -> None:
        """The backend dispatched one received datagram: run the control step it triggered right
        here, in the receive task, instead of waking the control task (one event-loop pass
        less between the telemetry and the setpoint). The control task stays the watchdog."""
        trig = self.state.trigger
        if trig.pending:
            trig.pending = False
            self.control_once()

    def control_once(self) -> None:
        app, trig = self.state, self.state.trigger
        trig.tick.set()
        trig.tick = asyncio.Event()
        keepalive = trig.lockstep and app.phase == "idle"  # keep the lockstep clock running
        if not app.streaming and not keepalive:
            return
        state = app.intake.state()
        if state is None:
            if keepalive and trig.system_time_ms is not None:
                self.send(self.neutral_setpoint(None), trig.system_time_ms, force=True)
            return
        if keepalive:
            self.send(self.neutral_setpoint(state), trig.system_time_ms or 0, force=True)
            return
        if trig.lockstep:
            t_ms = trig.system_time_ms if trig.system_time_ms is not None else int(state.t_s * 1000)
        else:
            if state.t_s - self.last_step_t_s < 0.5 * app.period_s:
                return
            t_ms = round(state.t_s * 1000)
        self.last_step_t_s = state.t_s
        if app.phase == "prestream":
            self.send(self.neutral_setpoint(state), t_ms)
            return
        self.mission_step(state, t_ms)

    def check_staleness_now(self) -> None:
        if self.state.phase != "mission":
            return
        trip = self.state.monitor.check_staleness(self.state.intake.staleness_s())
        if trip is not None:
            self.on_trip(trip)

    def neutral_setpoint(self, state: CargoState | None) -> boundary.AttitudeTargetNedFrd:
        # level, current heading, zero thrust: what the vehicle sees before the mission starts
        w, x, y, z = state.uav_quat_wxyz if state is not None else (1.0, 0.0, 0.0, 0.0)
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        return boundary.attitude_target_from_command(Command(quat_wxyz=q, thrust_n=0.0), self.state.mapper)

    def send(self, sp: boundary.AttitudeTargetNedFrd, t_ms: int, force: bool = False) -> None:
        app = self.state
        if not app.streaming and not force:
            return
        if not app.backend.send_attitude_target_nowait(sp, t_ms):
            task = asyncio.ensure_future(app.backend.send_attitude_target(sp, t_ms))
            task.add_done_callback(_log_task_error)
            if app.phase == "mission":
                t_trig, done_us = app.trigger.t_rx, app.samples.send_done_us

                def done(_t: Any, t_trig: float = t_trig) -> None:
                    done_us.append((time.monotonic() - t_trig) * 1e6)

                task.add_done_callback(done)
        self.last_sp, self.last_sp_ms = sp, t_ms
        app.samples.setpoint_times.append(time.monotonic())

    def mission_step(self, state: CargoState, t_ms: int) -> None:
        from companion.logs.rows import make_row

        app, samples = self.state, self.state.samples
        assert app.stepper is not None  # built in OffboardApp.run before any setpoint
        t_start = time.monotonic()
        if samples.t0_mission_s is None:
            samples.t0_mission_s = state.t_s
        samples.mission_steps += 1
        samples.t_last_mission_s = state.t_s
        rel = dataclasses.replace(state, t_s=state.t_s - samples.t0_mission_s)
        stale = app.intake.staleness_s()
        cable = app.intake.cable
        trip = app.monitor.check_staleness(stale)
        if trip is not None:
            self.on_trip(trip)
            return
        try:
            out = app.stepper.step(rel)
        except Exception as exc:  # a controller bug must not leave the vehicle commanded blindly
            log.exception("controller step failed")
            self.on_trip(Trip("controller", f"controller error: {type(exc).__name__}: {exc}", "hold"))
            return
        step, sp = out.mode_step, out.setpoint
        if sp is None:  # a step built without the wire (offline only): never fly on without a setpoint
            self.on_trip(Trip("controller", "controller error: the mission step made no setpoint", "hold"))
            return
        self.send(sp, t_ms)
        t_sent = time.monotonic()
        lat_us = (t_sent - app.trigger.t_rx) * 1e6
        samples.latencies_us.append(lat_us)
        samples.compute_us.append((t_sent - t_start) * 1e6)
        samples.mission_sp_times.append(t_sent)
        samples.steps += 1
        if sp.saturated and t_sent - self.sat_warn_t > 1.0:
            self.sat_warn_t = t_sent
            msg = (
                f"t={rel.t_s:.2f} s: thrust saturated: {step.command.thrust_n:.2f} N -> "
                f"{sp.thrust_norm_raw:.3f} normalised, clamped to {sp.thrust_norm:.3f}"
            )
            log.warning("%s", msg)
            app.progress(msg)
        for tr in out.transitions:
            if app.runlog is not None:
                app.runlog.transition(tr)
            app.progress(f"t={tr.t_s:6.2f} s  {tr.from_mode} -> {tr.to_mode}  ({tr.reason})")
        if app.runlog is not None:
            extra: dict[str, Any] = {
                "thrust_norm": sp.thrust_norm,
                "thrust_norm_raw": sp.thrust_norm_raw,
                "thrust_saturated": int(sp.saturated),
                "latency_us": round(lat_us, 1),
                "compute_us": round(samples.compute_us[-1], 1),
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
            app.runlog.write_row(
                make_row(
                    rel.t_s,
                    step.mode,
                    rel,
                    step.reference,
                    step.command,
                    g_m_s2=app.mission.params.g_m_s2,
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
            app.stop()
            if step.aborted:
                app.outcome.finish(False, EXIT_ABORTED, f"mission aborted: {step.reason}")
            else:
                app.outcome.finish(True, EXIT_COMPLETED, step.reason or "mission completed")
        elif rel.t_s > app.opts.max_flight_s:
            self.on_trip(Trip("timeout", f"flight exceeded {app.opts.max_flight_s:.0f} s", "hold"))

    def on_trip(self, trip: Trip) -> None:
        app, outcome = self.state, self.state.outcome
        if app.phase == "stopped":
            return
        app.stop()  # no further setpoint
        outcome.trip = trip
        outcome.t_trip_mono = time.monotonic()
        outcome.trip_silence_s = outcome.t_trip_mono - app.t_last_rx_mono  # since the last message in
        abort_machine(app, f"failsafe: {trip.reason}")
        log.warning("failsafe %s: %s -> %s", trip.kind, trip.reason, trip.action)
        app.progress(f"FAILSAFE {trip.kind}: {trip.reason} -> {trip.action.upper()}")
        code = EXIT_ERROR if trip.kind == "controller" else EXIT_FAILSAFE
        outcome.finish(False, code, f"failsafe {trip.kind}: {trip.reason}")


def abort_machine(app: AppState, reason: str) -> None:
    """Tell the mode machine the flight is over (its record says why); never raises: the caller
    is stopping the vehicle and must go on."""
    if app.machine is not None:
        with contextlib.suppress(Exception):
            app.machine.request_abort(reason)


def _log_task_error(task: asyncio.Future[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("send failed: %s", task.exception())
