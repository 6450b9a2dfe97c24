"""The control loop of the offboard app: one mission step per telemetry trigger, setpoints out.

`ControlLoop._control_loop` is the `control` task (the watchdog: a missed cycle re-sends the last
setpoint); `_on_batch_end` runs the step the receive loop triggered at the end of its datagram;
`_mission_step` runs the mode machine and controller, logs the row and ends the flight when the
mission is done; `_on_trip` stops the stream on a failsafe. Timing rules: companion.app.offboard.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import logging
import math
import time
from typing import Any

from companion.app.app_state import AppState
from companion.app.failsafe import Trip
from companion.app.options import EXIT_ABORTED, EXIT_COMPLETED, EXIT_ERROR, EXIT_FAILSAFE
from companion.flight.limits import tilt_deg
from companion.link import boundary
from companion.model.state import CargoState, Command

# the app's one logger, as before the split (`companion fly` quiets it without --verbose)
log = logging.getLogger("companion.app.offboard")


class ControlLoop(AppState):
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
        from companion.logs.rows import make_row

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


def _log_task_error(task: asyncio.Future[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("send failed: %s", task.exception())
