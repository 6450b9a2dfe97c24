"""The simulator's input: received bytes → parsed, checked messages waiting to be handled.

`Intake.parse` runs every datagram (or stream chunk) through one robust pymavlink parser, drops
what incoming loss faults drop, refuses frames whose signature does not check (PX4 with a key),
holds messages for the rx latency fault (real time only: lockstep has no link latency on input)
and queues the rest in ``pending``, which the clock and `process_pending` empty.
"""

from __future__ import annotations

import heapq
import logging
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.link.signing import SIG_OK, SIG_UNSIGNED, UNSIGNED_ALLOWED_MSG_IDS, SignatureVerifier
from companion.link.transport import Transport
from sitl_sim.plant.faults import FaultInjector
from sitl_sim.shell.shared import SimTime, WireCounters

log = logging.getLogger("sitl_sim.server")

RX_DELAYED_MAX = 100_000  # messages held by latency at most: a flood cannot exhaust memory
DRAIN_MAX = 20_000  # items read from the transport per drain


class Intake:
    """Parsing, signature checks and the rx latency fault (``sysid``/``compid``: our identity)."""

    def __init__(
        self,
        time: SimTime,
        faults: FaultInjector,
        link_rng: np.random.Generator,
        rx_link_rng: np.random.Generator,
        counters: WireCounters,
        *,
        sysid: int,
        compid: int,
        lockstep: bool,
        signing_key: bytes | None,
    ) -> None:
        self.time = time
        self.faults = faults
        self.link_rng = link_rng  # shared with the outbox's loss draws: one stream, as before
        self.rx_link_rng = rx_link_rng
        self.counters = counters
        self.lockstep = lockstep
        self.datagram = True  # one item is one whole datagram (set from the transport at start)
        self.started_clock = not lockstep  # lockstep: the clock starts with the first message
        self.pending: deque[Any] = deque()
        self._rx_delayed: list[tuple[float, int, Any]] = []
        self._delay_seq = 0
        self._parser = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser.robust_parsing = True
        self._verifier = SignatureVerifier(signing_key) if signing_key is not None else None

    def drain(self, tr: Transport) -> None:
        """Parse what the transport holds now."""
        for _ in range(DRAIN_MAX):
            data = tr.recv_nowait()
            if data is None:
                return
            self.parse(data)

    def _reset_parser(self) -> None:
        p = self._parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2

    def parse(self, data: bytes) -> None:
        if self.faults.drop(self.time.t_s, self.link_rng, incoming=True):
            return
        try:
            msgs = self._parser.parse_buffer(data)
        except Exception:  # pymavlink may raise on pathological input even in robust mode
            msgs = None
            self.counters.rx_bad += 1
            self._reset_parser()
        if self.datagram:
            # one datagram holds whole packets: never let garbage carry into the next one
            self._reset_parser()
        bad = 0 if msgs else int(self.datagram and bool(data))
        for m in msgs or ():
            if isinstance(m, mavlink.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                bad += 1
                continue
            if self._verifier is not None and not self._signature_accepted(m):
                continue
            if not self.lockstep:
                delay = self.faults.rx_delay_s(self.rx_link_rng)
                if delay > 0.0:
                    if len(self._rx_delayed) >= RX_DELAYED_MAX:
                        self.faults.dropped_in += 1
                        continue
                    self._delay_seq += 1
                    heapq.heappush(self._rx_delayed, (self.time.t_s + delay, self._delay_seq, m))
                    continue
            self.pending.append(m)
        # a datagram counts once however much garbage it held; a byte stream counts bad frames
        self.counters.rx_bad += min(bad, 1) if self.datagram else bad
        if not self.started_clock and self.pending:
            self.started_clock = True

    def _signature_accepted(self, m: Any) -> bool:
        """PX4 with a key: signed frames must verify and rise in time per stream; unsigned ones
        are refused except the few a radio or a receiver cannot sign (RADIO_STATUS, ...)."""
        assert self._verifier is not None
        verdict = self._verifier.check(bytes(m.get_msgbuf()), m.get_srcSystem(), m.get_srcComponent())
        if verdict == SIG_OK:
            return True
        if verdict == SIG_UNSIGNED and m.get_msgId() in UNSIGNED_ALLOWED_MSG_IDS:
            return True
        self.counters.signing_rejected["unsigned" if verdict == SIG_UNSIGNED else verdict] += 1
        return False

    def release_rx_delayed(self) -> None:
        """Incoming messages whose latency (sim time) has passed join the queue, in order."""
        q = self._rx_delayed
        t = self.time.t_s + 1e-12
        while q and q[0][0] <= t:
            self.pending.append(heapq.heappop(q)[2])

    def process_pending(self, limit: int, handle: Callable[[Any], bool]) -> None:
        """Handle up to ``limit`` queued messages; the rest wait for the next tick."""
        for _ in range(limit):
            if not self.pending:
                return
            handle(self.pending.popleft())
        if self.pending:
            log.debug("sitl-sim: %d messages left for the next tick (flood)", len(self.pending))
