"""The simulator's output queue: every packet pymavlink packs goes through `Outbox.out`.

Loss and latency faults act here (a delayed packet waits in a heap keyed by simulated time);
packets are coalesced into datagrams of up to ~1200 bytes (PX4 also sends several MAVLink
packets per UDP datagram; 4096 bytes on a byte stream) and flushed at the end of each tick,
burst and batch of handled messages. Signing of what goes out is set up here too.
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.link.signing import timestamp_now
from companion.link.transport import Transport, TransportClosed
from sitl_sim.plant.faults import FaultInjector
from sitl_sim.shell.shared import SimTime, WireCounters

log = logging.getLogger("sitl_sim.server")


def sign_outgoing(mavs: tuple[Any, ...], key: bytes) -> None:
    """Sign everything these pymavlink senders pack (link id 0, timestamps from the wall clock)."""
    for mav in mavs:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = timestamp_now()


def refresh_signing_clock(mavs: tuple[Any, ...]) -> None:
    """pymavlink adds 1 (10 µs) per signed frame: keep the streams on the wall clock, since a
    receiver refuses a new stream more than a minute behind its own."""
    now = timestamp_now()
    for mav in mavs:
        if mav.signing.timestamp < now:
            mav.signing.timestamp = now


@dataclass(eq=False)
class Outbox:
    """Packets out: faults, coalescing, flushing to ``transport()`` (None before start).
    ``link_rng`` is shared with the intake's loss draws: one stream for both directions."""

    time: SimTime
    faults: FaultInjector
    link_rng: np.random.Generator
    counters: WireCounters
    transport: Callable[[], Transport | None]
    tx_limit: int = 1200
    _txbuf: bytearray = field(init=False, default_factory=bytearray)
    _delayed: list[tuple[float, int, bytes]] = field(init=False, default_factory=list)
    _delay_seq: int = field(init=False, default=0)
    _marker: bool = field(init=False, default=False)

    def set_datagram(self, datagram: bool) -> None:
        """Coalesce up to ~1200 bytes per UDP datagram, 4096 on a byte stream."""
        self.tx_limit = 1200 if datagram else 4096

    def out(self, buf: bytes) -> None:
        """pymavlink's write target: drop, delay or queue one packet."""
        t = self.time.t_s
        if self.faults.drop(t, self.link_rng, incoming=False):
            return
        delay = 0.0 if self._marker else self.faults.tx_delay_s(self.link_rng)
        if delay > 0.0:
            self._delay_seq += 1
            heapq.heappush(self._delayed, (t + delay, self._delay_seq, bytes(buf)))
            return
        self.send_raw(buf)

    @contextmanager
    def undelayed(self) -> Iterator[None]:
        """Packets sent inside are not delayed by latency faults (loss still applies): the
        lockstep end-of-burst marker is part of the protocol, not of the link."""
        self._marker = True
        try:
            yield
        finally:
            self._marker = False

    def send_raw(self, buf: bytes) -> None:
        """Queue one packet; flush when the datagram is full."""
        self._txbuf += buf
        self.counters.tx_messages += 1
        if len(self._txbuf) >= self.tx_limit:
            self.flush()

    def flush(self) -> None:
        tr = self.transport()
        if not self._txbuf or tr is None:
            return
        data = bytes(self._txbuf)
        self._txbuf.clear()
        try:
            tr.send_nowait(data)
        except TransportClosed:
            raise
        except OSError as exc:
            log.debug("sitl-sim: send failed: %s", exc)

    def flush_delayed(self) -> None:
        """Queue the delayed packets whose latency (sim time) has passed."""
        t = self.time.t_s
        while self._delayed and self._delayed[0][0] <= t + 1e-12:
            self.send_raw(heapq.heappop(self._delayed)[2])
