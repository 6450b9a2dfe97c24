"""Asyncio byte transports behind one small interface, selected by a link URL.

`Transport`: ``await send(data)``, ``await recv() -> bytes`` (one datagram for UDP and the
in-memory pair, one chunk of the byte stream for serial and TCP), ``close()``, and the async
context manager protocol. `open_transport(url)` builds the right one from the grammar in
`companion.link.url`; `memory_pair()` gives two connected in-process ends for tests.

Semantics shared by every implementation:
- ``send`` never blocks for long: when there is nobody to send to yet (``udpin``/``tcpin``
  before the first peer) the data is dropped and counted in ``dropped_tx``.
- ``recv`` raises `TransportClosed` once the transport is closed (by either side for the pair).
- Received data waits in a bounded queue (``rx_queue_max`` items); on overflow the oldest item
  is dropped and counted in ``dropped_rx`` so a flood cannot exhaust memory.
- ``datagram`` says whether one received item is one whole datagram (UDP, the pair) or a piece
  of a byte stream (serial, TCP); a parser must not carry state across datagrams.
- ``recv_datagram()`` gives the item with its source address (None where there is none).

Peer locking (UDP, ``lock_peer=True`` in `open_transport`, what the companion uses): the transport
talks to one peer, never to whoever sent last. ``udpout``: the peer is the configured address
from the start. ``udpin``: nothing is sent until `UdpTransport.lock` names the peer (the backend
calls it with the address of the autopilot's first heartbeat); until then every datagram is
delivered so that heartbeat can be found. Once the peer is known, only datagrams from it and
from the sources named with `UdpTransport.allow_source` (e.g. a motion-capture bridge) are
delivered; the others are dropped and counted in ``rejected_foreign``. Without ``lock_peer``
(the bundled simulator's server side) ``udpin`` answers the last sender as before.
No MAVLink here: bytes only.

The parts: `base` (the `Transport` base class, its errors, `LinkCounters`), `memory` (the
in-process pair), `udp`, `serial_port` (raw termios; also any byte-stream fd) and `tcp` (a server,
one client at a time); here `open_transport` picks one by URL. Import from this package.
"""

from __future__ import annotations

from companion.link.transport.base import (
    RX_QUEUE_MAX,
    LinkCounters,
    Transport,
    TransportClosed,
    TransportError,
)
from companion.link.transport.memory import MemoryTransport, memory_pair
from companion.link.transport.serial_port import SerialTransport, open_fd_transport
from companion.link.transport.tcp import TcpInTransport
from companion.link.transport.udp import UdpTransport
from companion.link.url import LinkUrl, parse_url

__all__ = [
    "RX_QUEUE_MAX",
    "LinkCounters",
    "MemoryTransport",
    "SerialTransport",
    "TcpInTransport",
    "Transport",
    "TransportClosed",
    "TransportError",
    "UdpTransport",
    "memory_pair",
    "open_fd_transport",
    "open_transport",
]


async def open_transport(url: str | LinkUrl, *, lock_peer: bool = False) -> Transport:
    """Open the transport a URL names (raises `UrlError` or `TransportError`, one line each).
    ``lock_peer``: on UDP, talk to one peer only (module docstring); ignored for streams."""
    link = parse_url(url) if isinstance(url, str) else url
    t: UdpTransport | SerialTransport | TcpInTransport
    if link.scheme in ("udpin", "udpout"):
        t = UdpTransport(link, lock_peer=lock_peer)
    elif link.scheme == "serial":
        t = SerialTransport(link)
    elif link.scheme == "tcpin":
        t = TcpInTransport(link)
    else:  # pragma: no cover - parse_url rejects others
        raise TransportError(f"{link}: unsupported scheme")
    await t.open()
    return t
