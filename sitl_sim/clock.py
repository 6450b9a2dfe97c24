"""The simulator's clock: real time (``speed`` × real time) or lockstep (docs/lockstep.md).

`Clock` owns only the pacing; what a tick does (intake, handling, physics, telemetry) is done by
the parts `sitl_sim.server.SitlServer` wires (`sitl_sim.shell`), reached through `ClockHost` (the
server's public counters) and `ClockHooks` (the steps, passed as bound methods). Logging only;
never prints.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from companion.link.transport import Transport
from sitl_sim.wire.telemetry import time_ms

log = logging.getLogger(__name__)


class ClockHost(Protocol):
    """The server's clock counters, public because tests and the CLI read (and tune) them."""

    tick_s: float
    free_running: bool
    lockstep_timeouts: int
    lockstep_timeout_s: float
    overruns: int

    @property
    def t_s(self) -> float: ...


@dataclass(frozen=True)
class ClockHooks:
    """The steps of a tick, in the order the loops call them."""

    stopping: Callable[[], bool]
    ticks: Callable[[], int]  # ticks done
    pending: deque[Any]  # parsed messages not yet handled (the intake's queue)
    drain_transport: Callable[[], None]
    release_rx_delayed: Callable[[], None]
    process_pending: Callable[[int], None]
    parse: Callable[[bytes], None]
    handle: Callable[[Any], bool]  # True if the message releases the current lockstep period
    tick: Callable[[], None]  # physics + logic + real-time telemetry
    step: Callable[[], None]  # physics + logic only (lockstep sends its own burst)
    emit_lockstep_burst: Callable[[], None]
    repeat_heartbeat: Callable[[], None]  # the HEARTBEAT again, same sequence number
    flush_tx: Callable[[], None]


class Clock:
    """Runs the server's ticks until ``hooks.stopping()``."""

    def __init__(self, host: ClockHost, hooks: ClockHooks) -> None:
        self.host = host
        self.hooks = hooks
        self.release_stamp: int | None = None  # time_boot_ms a setpoint must carry to release

    async def run_realtime(self, loop: asyncio.AbstractEventLoop, speed: float) -> None:
        host, hk = self.host, self.hooks
        wall_per_tick = host.tick_s / speed
        t0 = loop.time()
        k0 = hk.ticks()
        while not hk.stopping():
            hk.drain_transport()
            hk.release_rx_delayed()
            hk.process_pending(5000)
            hk.tick()
            hk.flush_tx()
            target = t0 + (hk.ticks() - k0) * wall_per_tick
            delay = target - loop.time()
            if delay < -0.25:  # far behind: do not try to catch up, restart the schedule
                host.overruns += 1
                t0, k0 = loop.time(), hk.ticks()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    async def run_lockstep(self, loop: asyncio.AbstractEventLoop, tr: Transport) -> None:
        host, hk = self.host, self.hooks
        # the clock starts with the first message from a client; until then the HEARTBEAT is
        # repeated every wall second (same sequence number, so runs stay byte-identical)
        while not hk.stopping() and not hk.pending:
            try:
                async with asyncio.timeout(1.0):
                    data = await tr.recv()
            except TimeoutError:
                hk.repeat_heartbeat()
                hk.flush_tx()
                continue
            hk.parse(data)
        wall_per_tick = host.tick_s
        while not hk.stopping():
            stamp = time_ms(host.t_s)
            hk.emit_lockstep_burst()
            hk.flush_tx()
            deadline = loop.time() + (wall_per_tick if host.free_running else host.lockstep_timeout_s)
            released = await self.wait_release(tr, stamp, deadline)
            if released and host.free_running:
                host.free_running = False
                log.info("sitl-sim: lockstep resumed at t=%.3f s", host.t_s)
            elif not released and not host.free_running:
                host.free_running = True
                host.lockstep_timeouts += 1
                log.warning(
                    "sitl-sim: no setpoint for t=%.3f s within %.2f s: running in real time",
                    host.t_s,
                    host.lockstep_timeout_s,
                )
            if not released:
                # real-time pacing while free-running
                delay = deadline - loop.time()
                if delay > 0:
                    await asyncio.sleep(delay)
            hk.step()

    async def wait_release(self, tr: Transport, stamp: int, deadline: float) -> bool:
        hk = self.hooks
        self.release_stamp = stamp
        # right after the burst the client's answer cannot be in yet: wait on the event loop
        # first (no failing non-blocking read); afterwards drain what the kernel holds
        waited = False
        try:
            while not hk.stopping():
                while hk.pending:
                    msg = hk.pending.popleft()
                    if hk.handle(msg):
                        hk.flush_tx()
                        return True
                data = tr.recv_nowait() if waited else None
                if data is None:
                    hk.flush_tx()  # answers (ACKs, PARAM_VALUE) before waiting
                    data = await tr.recv_until(deadline)
                    waited = True
                    if data is None:
                        return False
                hk.parse(data)
            return False
        finally:
            self.release_stamp = None
