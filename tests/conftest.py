"""Shared fixtures for loopback tests (generic: any engineer may use them).

- `pty_pair`: a pseudo-terminal pair ``(master_fd, slave_path)``; open the slave with
  ``open_transport(f"serial://{slave_path}:57600")`` and wrap the master with
  ``open_fd_transport(master_fd)``. Both fds are closed after the test.
- `run_async`: run a coroutine to completion under a wall-clock bound (no pytest-asyncio here).
- `sitl_config`: a `sitl_sim.server.SitlConfig` listening on an ephemeral 127.0.0.1 UDP port
  (``udpin://127.0.0.1:0``), seeded, real-time x1; override fields with `dataclasses.replace`.
  Start it with ``async with SitlServer(cfg) as sim:`` and read ``sim.local_address``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Callable, Coroutine, Iterator
from typing import Any

import pytest


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    try:
        yield master, path
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def run_async() -> Callable[..., Any]:
    def run(coro: Coroutine[Any, Any, Any], timeout_s: float = 60.0) -> Any:
        async def bounded() -> Any:
            async with asyncio.timeout(timeout_s):
                return await coro

        return asyncio.run(bounded())

    return run


@pytest.fixture
def sitl_config() -> Any:
    from sitl_sim.server import SitlConfig

    return SitlConfig(connect="udpin://127.0.0.1:0", seed=1)


class MavClient:
    """A minimal pymavlink client over any `companion.link.transport` end (tests only).

    Use as ``async with MavClient(transport) as c:``; a reader task parses everything that
    arrives into ``c.messages`` (in order) and ``c.latest[(type, compid)]``. ``await
    c.wait(pred, timeout_s)`` waits for the first new message satisfying ``pred``.
    Sends a GCS HEARTBEAT (type 6) on entry.
    """

    def __init__(self, transport: Any, sysid: int = 255, compid: int = 190) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.mavlink = mavlink
        self.t = transport
        self._out: list[bytes] = []
        sink = type("Sink", (), {"write": lambda _s, b: self._out.append(bytes(b))})()
        self.mav = mavlink.MAVLink(sink, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list[Any] = []
        self.latest: dict[tuple[str, int], Any] = {}
        self._event = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> MavClient:
        self._task = asyncio.create_task(self._reader(), name="mavclient reader")
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 0))
        await self.flush()
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        self.t.close()

    async def _reader(self) -> None:
        from companion.link.transport import TransportClosed

        try:
            while True:
                data = await self.t.recv()
                for m in self.parser.parse_buffer(data) or []:
                    if m.get_type() == "BAD_DATA":
                        continue
                    self.messages.append(m)
                    self.latest[(m.get_type(), m.get_srcComponent())] = m
                self._event.set()
        except TransportClosed:
            pass

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    async def flush(self) -> None:
        out, self._out = self._out, []
        for b in out:
            await self.t.send(b)

    async def wait(self, pred: Callable[[Any], bool], timeout_s: float, start: int | None = None) -> Any:
        """First message from index `start` (default: now) for which pred(msg) is true."""
        i = len(self.messages) if start is None else start
        async with asyncio.timeout(timeout_s):
            while True:
                while i < len(self.messages):
                    m = self.messages[i]
                    i += 1
                    if pred(m):
                        return m
                self._event.clear()
                await self._event.wait()

    async def command(
        self, command: int, *params: float, target_component: int = 1, timeout_s: float = 5.0
    ) -> Any:
        """COMMAND_LONG with NaN for unused params (as MAVSDK does); returns the first COMMAND_ACK."""
        p = [float(v) for v in params] + [float("nan")] * (7 - len(params))
        start = len(self.messages)
        self.send(self.mav.command_long_encode(1, target_component, command, 0, *p))
        await self.flush()
        return await self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, start
        )

    def attitude_target(
        self,
        time_boot_ms: int,
        q_ned_frd: tuple[float, ...],
        thrust: float,
        type_mask: int = 7,
        rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.send(
            self.mav.set_attitude_target_encode(
                time_boot_ms, 1, 1, type_mask, list(q_ned_frd), *rates_frd, thrust
            )
        )


@pytest.fixture
def mav_client() -> type[MavClient]:
    return MavClient
