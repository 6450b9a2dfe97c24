"""The exit paths of the offboard app: leave the vehicle commanded (Hold, Land or disarmed on the
ground) and confirm it by heartbeat, bounded by `safe_mode_budget_s`; after a failsafe, listen to
what the vehicle does on its own and record it for summary.json (`vehicle_after_exit`).
"""

from __future__ import annotations

import asyncio
import logging
import time

from companion.app.app_state import AppState
from companion.app.options import EXIT_INTERRUPTED, FlyResult
from companion.link.backend import PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND, PX4_SUB_AUTO_LOITER, VehicleStatus

# the app's one logger, as before the split (`companion fly` quiets it without --verbose)
log = logging.getLogger("companion.app.offboard")


class ExitPaths(AppState):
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
