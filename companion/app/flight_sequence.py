"""The flight sequence of the offboard app (the `sequence` task): heartbeat → identity and
parameters → telemetry rates → healthy telemetry → pre-flight checks → setpoints streamed
≥ `PRESTREAM_S` → OFFBOARD → arm → mission → wind down (companion.app.exit_paths).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from typing import Any

from companion.app.app_state import AppState
from companion.app.exit_paths import safe_mode, wind_down
from companion.app.link_setup import (
    ATTITUDE_QUATERNION,
    LOCAL_POSITION_NED,
    ODOMETRY,
    PARAM_TRIES,
    LinkSetupReport,
    StreamCheck,
    assume,
    failed_streams,
    read_param_with_backoff,
    sleep_bounded,
    verify_telemetry_rates,
)
from companion.app.options import EXIT_USAGE, FlyError
from companion.flight.preflight import preflight_message, preflight_problems, preflight_warnings
from companion.link.backend import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    RESULT_NAMES,
    VehicleStatus,
)

# link_errors() entries that say why a vehicle's frames were dropped
LINK_REFUSALS = ("bad signature", "unsigned rejected", "replays rejected", "foreign datagrams")
PRESTREAM_S = 1.2  # PX4 wants ≥ 1 s of setpoints before OFFBOARD


async def run_sequence(app: AppState) -> None:
    """The `sequence` task: the flight from the first heartbeat to the vehicle left safe."""
    try:
        await _wait_finished_or(app, _preflight(app))
        app.phase = "prestream"
        app.streamed = True
        app.progress(f"streaming setpoints for {PRESTREAM_S:.1f} s before OFFBOARD")
        await _wait_finished_or(app, _stream_for(app, PRESTREAM_S))
        app.offboard_requested = True
        ok = await _wait_finished_or(app, _command_mode(app, PX4_MAIN_OFFBOARD, 0, "offboard"))
        if not ok:
            raise FlyError("vehicle refused OFFBOARD after retries (is the setpoint stream reaching it?)")
        app.progress("vehicle in OFFBOARD")
        ok = await _wait_finished_or(app, _command_arm(app))
        if not ok:
            raise FlyError("vehicle refused to arm after retries")
        app.progress("armed; mission starts")
        app.phase = "mission"
        await app.outcome.finished.wait()
    except _Finished:
        pass
    except FlyError:
        # the sequence failed after setpoints went out (OFFBOARD granted, arming refused...):
        # never leave the vehicle in OFFBOARD with the stream stopped. After an OFFBOARD request
        # the last heartbeat may predate the switch (the one showing it lost): Hold is then
        # sent anyway and confirmed only by a heartbeat that comes after it
        app.stop()
        st = app.backend.status
        if app.streamed and st is not None:
            seen = st.offboard or st.armed
            if seen or app.offboard_requested:
                await safe_mode(app, "hold", confirm_fresh=not seen)
        raise
    await wind_down(app)


async def _command_mode(app: AppState, main: int, sub: int, name: str) -> bool:
    """DO_SET_MODE with bounded retries, judged by the heartbeat."""

    def reached(s: VehicleStatus) -> bool:
        return s.main_mode == main and (main != PX4_MAIN_AUTO or s.sub_mode == sub)

    for attempt in range(1, app.opts.command_retries + 1):
        result = await app.backend.set_mode(main, sub, app.opts.command_timeout_s)
        if await app.backend.wait_status(reached, _confirm_s(app)):
            return True
        now = app.backend.status.mode_name if app.backend.status else "?"
        app.progress(
            f"{name}: attempt {attempt}/{app.opts.command_retries}: "
            f"ACK {RESULT_NAMES.get(result, result)}, heartbeat still shows {now}"
        )
    return False


async def _command_arm(app: AppState) -> bool:
    for attempt in range(1, app.opts.command_retries + 1):
        result = await app.backend.arm(True, app.opts.command_timeout_s)
        if await app.backend.wait_status(lambda s: s.armed, _confirm_s(app)):
            return True
        hint = ""
        if app.backend.statustexts:
            hint = f" (last vehicle message: {app.backend.statustexts[-1]})"
        app.progress(
            f"arm: attempt {attempt}/{app.opts.command_retries}: "
            f"ACK {RESULT_NAMES.get(result, result)}{hint}"
        )
        if (
            result not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS)
            and attempt < app.opts.command_retries
        ):
            await _periods(app, 10)
    return False


def _confirm_s(app: AppState) -> float:
    """How long the heartbeat has to show a commanded mode or arming (FlyOptions)."""
    return max(app.opts.confirm_timeout_s, app.opts.command_timeout_s)


async def _periods(app: AppState, n: int) -> None:
    """Wait for n control triggers (bounded by n·3 periods of wall time each)."""
    for _ in range(n):
        ev = app.trigger.tick  # a fresh event per control iteration: never already set
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(3 * app.period_s):
                await ev.wait()


async def _wait_finished_or(app: AppState, coro: Any) -> Any:
    """Run `coro` unless the flight finishes (interrupt, failsafe) first."""
    task = asyncio.ensure_future(coro)
    fin = asyncio.ensure_future(app.outcome.finished.wait())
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


async def _stream_for(app: AppState, duration_s: float) -> None:
    """Stream for `duration_s` of the autopilot's clock (sim time in lockstep), wall-bounded."""
    st = app.intake.state()
    t_start = st.t_s if st is not None else 0.0
    wall_end = time.monotonic() + 3.0 * duration_s + 2.0
    while time.monotonic() < wall_end:
        st = app.intake.state()
        if st is not None and st.t_s - t_start >= duration_s:
            return
        await _periods(app, 1)
    raise FlyError(f"telemetry stalled while streaming setpoints for {duration_s:.1f} s")


async def _preflight(app: AppState) -> None:
    b = app.backend
    app.progress("waiting for the vehicle's heartbeat")
    if not await b.wait_status(lambda s: True, app.opts.heartbeat_timeout_s):
        raise FlyError(
            f"no heartbeat from the vehicle within {app.opts.heartbeat_timeout_s:.0f} s"
            + _refusals(b.link_errors())
        )
    if b.rx_signed_without_key and app.mission.link.signing is None:
        raise FlyError(
            "the vehicle signs its MAVLink messages and this run has no key, so it would "
            "refuse our commands: pass --signing-key FILE (or link.signing in the mission)",
            EXIT_USAGE,
        )
    st = b.status
    assert st is not None
    app.progress(
        f"vehicle found: sysid {b.vehicle_sysid}, mode {st.mode_name}, autopilot {st.autopilot}"
    )
    # identity: the bundled simulator exposes SIM_LOCKSTEP; anything else is treated as real
    setup = app.link_setup = LinkSetupReport()
    first_s = app.opts.command_timeout_s / 3.0  # then doubling, PARAM_TRIES rounds

    async def read(name: str, tries: int = PARAM_TRIES) -> float | None:
        return await read_param_with_backoff(b, name, setup, first_timeout_s=first_s, tries=tries)

    # identity (SIM_LOCKSTEP exists only on sitl-sim): fewer rounds, a real PX4 has none
    lockstep = await read("SIM_LOCKSTEP", tries=4)
    is_sim = lockstep is not None
    if not is_sim and not app.opts.real_hardware and not app.opts.bundled:
        raise FlyError(
            "the vehicle does not identify as sitl-sim: pass --real-hardware "
            "(or link.real_hardware: true) to fly a real autopilot",
            EXIT_USAGE,
        )
    app.trigger.lockstep = bool(lockstep) if lockstep is not None else False
    if app.trigger.lockstep and not b.supports_lockstep:
        raise FlyError(
            f"the simulator runs in lockstep, which the {b.name} backend cannot drive "
            "(use --backend pymavlink, or run sitl-sim without --lockstep)",
            EXIT_USAGE,
        )
    if app.trigger.lockstep:
        hz = await read("SIM_LOCKSTEP_HZ")
        if hz is not None and abs(hz - app.opts.rate_hz) > 1e-6:
            app.progress(f"simulator lockstep at {hz:.0f} Hz; control rate follows it")
            app.opts.rate_hz = hz
            app.period_s = 1.0 / hz
        app.progress(f"simulator in lockstep at {app.opts.rate_hz:.0f} Hz")
        if app.trigger.system_time_ms is not None:
            app.trigger.due()  # release the period that is waiting for us
    hover = await read("MPC_THR_HOVER")
    if hover is not None and 0.0 < hover < 1.0:
        app.mapper = app.mapper.with_hover(hover)
        app.hover_source = "MPC_THR_HOVER from the autopilot"
    else:
        assume(setup, "MPC_THR_HOVER", f"hover thrust {app.mapper.thr_hover:.3f} ({app.hover_source})")
    app.progress(f"thrust: hover {app.mapper.thr_hover:.3f} normalised ({app.hover_source})")
    if app.opts.rate_ff == "lead":
        names = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P")
        gains = list(await asyncio.gather(*(read(n) for n in names)))
        if all(g is not None and g > 0.0 for g in gains):
            g0, g1, g2 = (float(g) for g in gains if g is not None)
            app.lead_gains = (g0, g1, g2)
            app.progress(
                "body-rate feed-forward folded into the attitude setpoint (MC_ROLL_P/PITCH_P/YAW_P "
                f"= {gains[0]:g}/{gains[1]:g}/{gains[2]:g})"
            )
        else:
            for n, g in zip(names, gains, strict=True):
                if g is None:
                    assume(setup, n, "body-rate feed-forward off")
            app.progress(
                "attitude gains MC_*_P not read after "
                f"{max(setup.params[n].tries for n in names)} rounds: body-rate feed-forward OFF"
            )
    if app.stepper is not None:  # what the autopilot said reaches the one mission step
        app.stepper.mapper, app.stepper.lead_gains = app.mapper, app.lead_gains
    sim_load = await read("SIM_LOAD_COMPID") if is_sim else None
    if sim_load is not None and int(sim_load) != app.intake.load_compid:
        app.progress(
            f"load ODOMETRY: the simulator sends it from compid {int(sim_load)} "
            f"(mission link.load_compid {app.intake.load_compid}): using {int(sim_load)}"
        )
        app.intake.load_compid = int(sim_load)
    await _verify_telemetry_rates(app)
    # in lockstep, bursts only start once the clock runs: our heartbeat started it
    if not await _wait_telemetry(app, app.opts.telemetry_wait_s):
        stale = app.intake.staleness_s()
        missing = [k for k, v in stale.items() if not math.isfinite(v)]
        hint = ""
        if "load" in missing and app.intake.other_odometry_compids:
            hint = (
                f"; ODOMETRY arrives from compid {sorted(app.intake.other_odometry_compids)}, "
                f"the mission's link.load_compid is {app.intake.load_compid}"
            )
        raise FlyError(
            f"no healthy telemetry within {app.opts.telemetry_wait_s:.0f} s"
            + (f" (never received: {', '.join(missing)}{hint})" if missing else "")
        )
    _checks(app)


async def _verify_telemetry_rates(app: AppState) -> None:
    """Every state stream at the control rate, confirmed by what arrives (link_setup), or one
    line and no flight: a control loop that silently runs slower is not flown."""
    b, rate = app.backend, app.opts.rate_hz
    assert app.link_setup is not None
    state_ids = (ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY)
    streams = [StreamCheck(b.vehicle_compid, m, rate, optional=m == ODOMETRY) for m in state_ids]
    if app.intake.load_compid is not None:
        streams.append(StreamCheck(app.intake.load_compid, ODOMETRY, rate))
    app.link_setup.streams = streams
    await verify_telemetry_rates(
        b, app.rate_meter, streams, wait_samples=lambda t: sleep_bounded(t, app.trigger.tick)
    )
    bad = failed_streams(streams)
    if bad:
        raise FlyError(f"telemetry rate not reached: {bad}")
    app.progress(
        "telemetry rates confirmed: "
        + ", ".join(f"{s.name} {s.observed_hz:.0f} Hz (ACK {s.ack}, {s.tries} req)" for s in streams)
    )


async def _wait_telemetry(app: AppState, timeout_s: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    cfg = app.mission.failsafes
    while loop.time() < deadline:
        stale = app.intake.staleness_s()
        if (
            app.intake.state() is not None
            and stale["attitude"] < cfg.telemetry_timeout_s
            and (stale["position"] < cfg.telemetry_timeout_s and stale["load"] < cfg.load_timeout_s)
        ):
            return True
        ev = app.trigger.tick
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(max(0.0, min(0.1, deadline - loop.time()))):
                await ev.wait()
    return False


def _checks(app: AppState) -> None:
    state = app.intake.state()
    assert state is not None
    problems, n_points = preflight_problems(state, app.mission, app.mapper)
    if problems:
        raise FlyError(preflight_message(problems), EXIT_USAGE)
    for warning in preflight_warnings(state, app.mission):
        app.progress(f"pre-flight warning: {warning}")
    cable = app.intake.cable
    weight_n = (app.mission.params.m_v_kg + app.mission.params.m_l_kg) * app.mission.params.g_m_s2
    app.progress(
        "pre-flight checks passed: estimates valid, load state present"
        + (f" (cable {cable.length_m:.2f} m)" if cable else "")
        + f", mission path inside the geofence ({n_points} points)"
        f", max thrust {app.mapper.max_thrust_n:.1f} N"
        f" = {app.mapper.max_thrust_n / weight_n:.2f} x loaded weight"
    )


def _refusals(errors: dict[str, int]) -> str:
    """What the link dropped, for the no-heartbeat line: a wrong key shows as bad signatures."""
    refused = {k: v for k, v in errors.items() if v and k in LINK_REFUSALS}
    if not refused:
        return ""
    hint = "; a different signing key?" if refused.get("bad signature") else ""
    return " (refused: " + ", ".join(f"{v} {k}" for k, v in refused.items()) + hint + ")"


class _Finished(Exception):
    """Internal: the flight finished (interrupt or failsafe) while a step was waiting."""

