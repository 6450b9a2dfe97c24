"""The transport interface: a bounded receive queue, counters, the context-manager protocol,
and the errors (`TransportError`, `TransportClosed`). The semantics every implementation
shares are in the package docstring."""

from __future__ import annotations

import asyncio
from collections import deque
from dataclasses import dataclass
from typing import Any

from companion.errors import CargoDqError

RX_QUEUE_MAX = 8192


class TransportError(CargoDqError, ConnectionError):
    """A transport could not be opened or failed."""


@dataclass(frozen=True, slots=True)
class LinkCounters:
    """What a link saw, for the run summary's ``link`` section: messages sent and received
    (whole MAVLink frames), datagrams rejected because they came from a foreign address,
    frames with a bad CRC, frames with a bad signature, unsigned frames refused (signing
    required), replayed or stale signed frames, and queue drops on either side."""

    sent: int = 0
    received: int = 0
    rejected_foreign: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    replay_rejected: int = 0
    rx_dropped: int = 0
    tx_dropped: int = 0


class TransportClosed(TransportError):
    """recv()/send() on a closed transport."""


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


class Transport:
    """Base class: a bounded receive queue, counters and the context-manager protocol."""

    kind = "base"
    datagram = False

    def __init__(self, rx_queue_max: int = RX_QUEUE_MAX) -> None:
        self._rx: deque[tuple[bytes, Any]] = deque()
        self._rx_max = rx_queue_max
        self._rx_waiter: asyncio.Future[None] | None = None
        self._closed = False
        self.dropped_rx = 0
        self.dropped_tx = 0
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.rejected_foreign = 0

    # -- receive side ---------------------------------------------------------------------
    def deliver(self, data: bytes, addr: Any = None) -> None:
        if self._closed or not data:
            return
        if len(self._rx) >= self._rx_max:
            self._rx.popleft()
            self.dropped_rx += 1
        self._rx.append((bytes(data), addr))
        self.bytes_rx += len(data)
        w = self._rx_waiter
        if w is not None and not w.done():
            w.set_result(None)

    async def recv(self) -> bytes:
        return (await self.recv_datagram())[0]

    async def recv_datagram(self) -> tuple[bytes, Any]:
        """The next received item and its source address (None for streams and the pair)."""
        while not self._rx:
            if self._closed:
                raise TransportClosed(f"{self.kind} transport closed")
            loop = asyncio.get_running_loop()
            self._rx_waiter = loop.create_future()
            try:
                await self._rx_waiter
            finally:
                self._rx_waiter = None
        return self._rx.popleft()

    async def recv_until(self, deadline: float) -> bytes | None:
        """The next received item, or None if nothing arrived by event-loop time ``deadline``.
        Cheaper than ``asyncio.timeout`` around `recv` (one future, one timer handle): the
        lockstep loops wait like this once per period."""
        if self._rx:
            return self._rx.popleft()[0]
        if self._closed:
            raise TransportClosed(f"{self.kind} transport closed")
        loop = asyncio.get_running_loop()
        if deadline <= loop.time():
            return None
        fut = self._rx_waiter = loop.create_future()
        timer = loop.call_at(deadline, _wake, fut)
        try:
            await fut
        finally:
            self._rx_waiter = None
            timer.cancel()
        if self._rx:
            return self._rx.popleft()[0]
        if self._closed:
            raise TransportClosed(f"{self.kind} transport closed")
        return None

    def recv_nowait(self) -> bytes | None:
        """The next received item, or None if nothing is waiting."""
        if self._rx:
            return self._rx.popleft()[0]
        if self._closed:
            raise TransportClosed(f"{self.kind} transport closed")
        return None

    # -- send side ------------------------------------------------------------------------
    async def send(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed(f"{self.kind} transport closed")
        self.send_nowait(data)

    def send_nowait(self, data: bytes) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        w = self._rx_waiter
        if w is not None and not w.done():
            w.set_result(None)
        self._close_impl()

    def _close_impl(self) -> None:
        pass

    async def __aenter__(self) -> Transport:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
