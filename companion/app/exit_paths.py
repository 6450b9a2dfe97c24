"""The exit paths of the offboard app: leave the vehicle commanded (Hold, Land or disarmed on the
ground) and confirm it by heartbeat, bounded by `safe_mode_budget_s`; after a failsafe, listen to
what the vehicle does on its own and record it for summary.json (`vehicle_after_exit`).
"""

from __future__ import annotations

import asyncio
import math
import time

from companion.app.app_state import AppState, log
from companion.app.options import EXIT_INTERRUPTED, FlyResult
from companion.link.backend import PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND, PX4_SUB_AUTO_LOITER, VehicleStatus


async def wind_down(app: AppState) -> None:
    """After the mission, a failsafe, a mode loss or an interrupt: leave the vehicle safe."""
    app.stop()
    if app.outcome.mode_lost is not None:
        app.progress(f"vehicle left OFFBOARD (now {app.outcome.mode_lost.mode_name}): stopped commanding")
        return
    if app.outcome.interrupt_reason is not None and app.outcome.result is None:
        app.outcome.result = FlyResult(False, EXIT_INTERRUPTED, app.outcome.interrupt_reason)
        if await safe_mode(app, "hold") and app.mission.failsafes.on_interrupt == "land":
            await safe_mode(app, "land")
        return
    res = app.outcome.result
    if res is None:
        return
    st = app.backend.status
    if app.outcome.trip is not None:
        await safe_mode(app, app.outcome.trip.action)
        await watch_vehicle(app, app.opts.failsafe_watch_s)
    elif app.streamed:
        # the mission ended (completed, or aborted after the mode machine's recovery), or the
        # sequence failed after setpoints went out: disarm on the ground, else PX4 Hold
        armed = st is not None and st.armed
        state = app.intake.state()
        on_ground = (
            state is not None and state.uav_pos_enu_m[2] < 0.15 and abs(state.uav_vel_enu_m_s[2]) < 0.2
        )
        if armed and on_ground:
            await disarm_on_ground(app)
        elif armed or not res.completed:
            await safe_mode(app, "hold")


async def disarm_on_ground(app: AppState) -> bool:
    """Disarm after landing, re-sent until the heartbeat shows it (bounded by
    `safe_mode_budget_s`): PX4 denies it until its land detector agrees ("Disarming denied:
    not landed", ~1 s). Meanwhile the stream has stopped, so the vehicle is put in Land
    (never OFFBOARD without setpoints), where PX4 also disarms by itself once landed."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + app.opts.safe_mode_budget_s
    ok, attempts, land_sent = False, 0, False
    while not ok and loop.time() < deadline:
        attempts += 1
        await app.backend.arm(False, app.opts.command_timeout_s)
        ok = await app.backend.wait_status(lambda s: not s.armed, app.opts.command_timeout_s)
        st = app.backend.status
        if not ok and not land_sent and st is not None and st.offboard:
            land_sent = True
            await app.backend.set_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND, app.opts.command_timeout_s)
    record_vehicle(app, app.backend.status, "disarm requested")
    log.info("disarm: %d request(s), confirmed %s", attempts, ok)
    app.progress("landed: disarmed" if ok
                  else f"landed: disarm not confirmed within {app.opts.safe_mode_budget_s:.0f} s")
    return ok


async def safe_mode(app: AppState, action: str, *, confirm_fresh: bool = False) -> bool:
    """Command Hold or Land and confirm it by heartbeat, re-sending until it holds or
    `safe_mode_budget_s` passes (a lost command, a blackout, is sent again). Land or
    disarmed also counts as safe when Hold was asked for (PX4's own failsafe may be ahead).
    `confirm_fresh`: the last heartbeat may be out of date (a mode request whose answer was
    lost), so the command is sent at least once and only a heartbeat received after a request
    confirms it."""
    sub = PX4_SUB_AUTO_LAND if action == "land" else PX4_SUB_AUTO_LOITER
    name = "Land" if action == "land" else "Hold"
    if app.backend.status is None:
        return False

    def safe(s: VehicleStatus) -> bool:
        if not s.armed and not s.offboard:
            return True
        return s.main_mode == PX4_MAIN_AUTO and s.sub_mode in (sub, PX4_SUB_AUTO_LAND)

    loop = asyncio.get_running_loop()
    deadline = loop.time() + app.opts.safe_mode_budget_s
    attempt = 0
    ok = False
    # heartbeats received before this (monotonic, as VehicleStatus.t_rx_s) do not confirm: the
    # first request goes out before any later one can arrive
    heard_after = time.monotonic() if confirm_fresh else -math.inf

    def confirmed(s: VehicleStatus) -> bool:
        return s.t_rx_s > heard_after and safe(s)

    while not ok and loop.time() < deadline:
        attempt += 1
        st = app.backend.status
        if st is not None and confirmed(st):
            ok = True
            break
        await app.backend.set_mode(PX4_MAIN_AUTO, sub, app.opts.command_timeout_s)
        remaining = max(0.0, deadline - loop.time())
        ok = await app.backend.wait_status(confirmed, min(app.opts.command_timeout_s, remaining))
    st = app.backend.status
    now = f"{st.mode_name}, {'armed' if st.armed else 'disarmed'}" if st is not None else "?"
    record_vehicle(app, st, f"{name} requested")
    if ok:
        app.progress(f"vehicle in {name} (heartbeat: {now}; {attempt} request(s))")
    else:
        app.progress(
            f"{name} not confirmed by the vehicle's heartbeat within "
            f"{app.opts.safe_mode_budget_s:.0f} s ({attempt} requests; last heartbeat: {now})"
        )
    return ok


def record_vehicle(app: AppState, st: VehicleStatus | None, why: str) -> None:
    """What the vehicle did after the companion stopped commanding (for summary.json)."""
    t0 = app.outcome.t_trip_mono if app.outcome.t_trip_mono is not None else time.monotonic()
    app.outcome.vehicle_after_exit.append({
        "t_s": round(time.monotonic() - t0, 3),
        "mode": st.mode_name if st is not None else None,
        "armed": st.armed if st is not None else None,
        "event": why,
    })


async def watch_vehicle(app: AppState, watch_s: float) -> None:
    """After a failsafe: keep listening for `watch_s` (bounded), logging every mode or arming
    change the vehicle makes on its own, until it is disarmed."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + watch_s
    st = app.backend.status
    if st is None:
        return
    last = (st.main_mode, st.sub_mode, st.armed)
    app.progress(f"listening to the vehicle for up to {watch_s:.0f} s (PX4's own failsafe may act)")
    while st is not None and st.armed:
        remaining = deadline - loop.time()
        if remaining <= 0:
            break
        seen = last

        def changed(s: VehicleStatus, seen: tuple[int, int, bool] = seen) -> bool:
            return (s.main_mode, s.sub_mode, s.armed) != seen

        if not await app.backend.wait_status(changed, remaining):
            break
        st = app.backend.status
        if st is None:
            break
        last = (st.main_mode, st.sub_mode, st.armed)
        record_vehicle(app, st, "vehicle changed")
        app.progress(f"vehicle on its own: now {st.mode_name}, {'armed' if st.armed else 'disarmed'}")
    st = app.backend.status
    if st is not None:
        record_vehicle(app, st, "stopped listening")
        armed = "armed" if st.armed else "disarmed"
        app.progress(f"vehicle when the companion left: {st.mode_name}, {armed}")
