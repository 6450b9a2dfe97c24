"""Loopback MAVLink peers for the link-security tests: a companion backend on 127.0.0.1 and
plain pymavlink peers (vehicle, attacker, motion-capture bridge) on their own ephemeral ports."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion.link.pymavlink_backend import PymavlinkBackend
from companion.link.transport import Transport, open_transport

HOLD = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16


async def until(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Wait for a condition, checking it every loop turn (bounded)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not pred():
        if loop.time() > deadline:
            return False
        await asyncio.sleep(0.002)
    return True


class Peer:
    """One pymavlink endpoint on its own UDP socket; signs when given a key, and verifies with
    pymavlink's parser when `verify_key` is given (unsigned frames then rejected)."""

    def __init__(self, tr: Transport, sysid: int, compid: int, key: bytes | None, verify_key: bytes | None):
        self.tr = tr
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 3
            from companion.link.signing import timestamp_now

            self.mav.signing.timestamp = timestamp_now()
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        if verify_key is not None:
            self.parser.signing.secret_key = verify_key
        self.received: list[Any] = []

    def send(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        self.tr.send_nowait(buf)
        return buf

    def send_raw(self, data: bytes) -> None:
        self.tr.send_nowait(data)

    def heartbeat(self, custom_mode: int = HOLD, armed: bool = False) -> bytes:
        base = 1 | (128 if armed else 0)
        return self.send(self.mav.heartbeat_encode(2, 12, base, custom_mode, 4))

    def poll(self) -> list[Any]:
        """Parse what arrived (each datagram on its own); return the new good messages."""
        new: list[Any] = []
        while (data := self.tr.recv_nowait()) is not None:
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    new.append(m)
        self.received.extend(new)
        return new

    async def wait_count(self, kind: str, n: int, timeout_s: float = 5.0) -> int:
        def enough() -> bool:
            self.poll()
            return sum(m.get_type() == kind for m in self.received) >= n

        await until(enough, timeout_s)
        return sum(m.get_type() == kind for m in self.received)


@contextlib.asynccontextmanager
async def peer(
    port: int, sysid: int, compid: int, key: bytes | None = None, verify_key: bytes | None = None
) -> AsyncIterator[Peer]:
    tr = await open_transport(f"udpout://127.0.0.1:{port}")
    try:
        yield Peer(tr, sysid, compid, key, verify_key)
    finally:
        tr.close()


@contextlib.asynccontextmanager
async def companion(url: str = "udpin://127.0.0.1:0", **kwargs: Any) -> AsyncIterator[PymavlinkBackend]:
    """A running companion backend; `seen` (a list attribute) collects every dispatched message."""
    be = PymavlinkBackend(url, **kwargs)
    await be.open()
    seen: list[Any] = []
    be.on_message = lambda msg, t: seen.append(msg)
    be.seen = seen  # type: ignore[attr-defined]
    task = asyncio.create_task(be.run())
    try:
        yield be
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await be.close()


def port_of(be: PymavlinkBackend) -> int:
    assert be.transport is not None
    return int(be.transport.local_address[1])  # type: ignore[attr-defined]
