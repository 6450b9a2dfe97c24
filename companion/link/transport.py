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
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import termios
import tty
from collections import deque
from dataclasses import dataclass
from typing import Any

from companion.errors import CargoDqError
from companion.link.url import LinkUrl, parse_url

log = logging.getLogger(__name__)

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


# ---------------------------------------------------------------------------------------
# in-memory pair
# ---------------------------------------------------------------------------------------
class MemoryTransport(Transport):
    """One end of an in-process pair: what one end sends, the other receives (datagrams)."""

    kind = "memory"
    datagram = True

    def __init__(self) -> None:
        super().__init__()
        self.peer: MemoryTransport | None = None

    def send_nowait(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed("memory transport closed")
        self.bytes_tx += len(data)
        peer = self.peer
        if peer is None or peer.closed:
            self.dropped_tx += 1
            return
        peer.deliver(data)

    def _close_impl(self) -> None:
        peer = self.peer
        if peer is not None and not peer.closed:
            peer.close()


def memory_pair() -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected in-memory transports (closing one closes the other)."""
    a, b = MemoryTransport(), MemoryTransport()
    a.peer, b.peer = b, a
    return a, b


# ---------------------------------------------------------------------------------------
# UDP
# ---------------------------------------------------------------------------------------
class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the peer is not up yet: normal on loopback.
        log.debug("udp error ignored: %s", exc)


class UdpTransport(Transport):
    """``udpin`` (listen) or ``udpout`` (send to a fixed address); see the module docstring for
    which peer it answers (``lock_peer``)."""

    datagram = True

    def __init__(self, url: LinkUrl, *, lock_peer: bool = False) -> None:
        super().__init__()
        self.url = url
        self.kind = url.scheme
        self.lock_peer = lock_peer
        self._udp: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self.remote: tuple[str, int] | None = None if url.scheme == "udpin" else (url.host, url.port)
        self.locked = False
        self._allowed: set[tuple[str, int]] = set()
        self.foreign_sources: set[tuple[str, int]] = set()  # the first few, for a diagnostic line

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
            if self.url.scheme == "udpin":
                sock.bind((self.url.host, self.url.port))
            else:
                # send from an ephemeral port on the interface that reaches the peer
                loopback = self.url.host.startswith("127.") or self.url.host == "localhost"
                local = "127.0.0.1" if loopback else ""
                sock.bind((local, 0))
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise TransportError(f"{self.url}: {exc.strerror or exc}") from exc
        if self.url.scheme == "udpout" and self.lock_peer:
            # compare source addresses numerically: "localhost" arrives as 127.0.0.1
            try:
                infos = await loop.getaddrinfo(self.url.host, self.url.port, family=socket.AF_INET)
            except OSError as exc:
                sock.close()
                raise TransportError(f"{self.url}: {exc.strerror or exc}") from exc
            host, port = infos[0][4][:2]
            self.remote = (str(host), int(port))
            self.locked = True
        self._sock = sock
        self._udp, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self), sock=sock)

    def lock(self, addr: tuple[str, int]) -> None:
        """Talk only to `addr` from now on (udpin with ``lock_peer``); a no-op once locked."""
        if self.locked:
            return
        self.remote = (addr[0], addr[1])
        self.locked = True

    def allow_source(self, host: str, port: int) -> None:
        """Deliver datagrams from host:port too (read only: nothing is sent there)."""
        self._allowed.add((host, port))

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._udp is not None
        host, port = self._udp.get_extra_info("sockname")[:2]
        return host, port

    def recv_nowait(self) -> bytes | None:
        """Like `Transport.recv_nowait`, but first pulls what waits in the kernel: asyncio reads
        one datagram per loop iteration, too slow for a flood or a busy loop."""
        if not self._rx and not self._closed and self._sock is not None:
            sock = self._sock
            for _ in range(1024):
                try:
                    data, addr = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:  # e.g. ICMP port unreachable reported on the next read
                    log.debug("udp recv error ignored: %s", exc)
                    continue
                self.on_datagram(data, addr)
        return super().recv_nowait()

    def on_datagram(self, data: bytes, addr: Any) -> None:
        src = (addr[0], addr[1])
        if not self.lock_peer:
            if self.url.scheme == "udpin":
                self.remote = src
        elif self.locked and src != self.remote and src not in self._allowed:
            self.rejected_foreign += 1
            if len(self.foreign_sources) < 8:
                self.foreign_sources.add(src)
            return
        self.deliver(data, src)

    def send_nowait(self, data: bytes) -> None:
        if self._closed or self._udp is None:
            raise TransportClosed(f"{self.kind} transport closed")
        if self.remote is None:
            self.dropped_tx += 1
            return
        self.bytes_tx += len(data)
        self._udp.sendto(data, self.remote)

    def _close_impl(self) -> None:
        if self._udp is not None:
            self._udp.close()


# ---------------------------------------------------------------------------------------
# serial (raw termios on the fd; works on a pty)
# ---------------------------------------------------------------------------------------
class SerialTransport(Transport):
    """A serial device in raw mode, read with the event loop's reader on its fd."""

    kind = "serial"
    READ_CHUNK = 4096

    def __init__(self, url: LinkUrl, *, own_fd: bool = True) -> None:
        super().__init__()
        self.url = url
        self._fd: int | None = None
        self._own_fd = own_fd
        self._tx: bytearray = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._writer_on = False

    async def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        speed = getattr(termios, f"B{self.url.baud}", None)
        if speed is None:
            raise TransportError(f"{self.url}: unsupported baud rate {self.url.baud}")
        try:
            fd = os.open(self.url.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise TransportError(f"{self.url}: {exc.strerror or exc}") from exc
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            attrs[4] = attrs[5] = speed
            attrs[2] |= termios.CLOCAL | termios.CREAD
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(fd)
            raise TransportError(f"{self.url}: not a terminal device ({exc})") from exc
        self.attach(fd)

    def attach(self, fd: int) -> None:
        self._loop = asyncio.get_running_loop()
        os.set_blocking(fd, False)
        self._fd = fd
        self._loop.add_reader(fd, self._on_readable)

    def _on_readable(self) -> None:
        if self._fd is None:
            return
        try:
            data = os.read(self._fd, self.READ_CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:  # e.g. EIO when the other end of a pty closed
            log.debug("serial read error: %s", exc)
            self._loop.remove_reader(self._fd)  # type: ignore[union-attr]
            return
        if data:
            self.deliver(data)

    def send_nowait(self, data: bytes) -> None:
        if self._closed or self._fd is None:
            raise TransportClosed("serial transport closed")
        self.bytes_tx += len(data)
        if self._tx:
            self._queue_tx(data)
            return
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self.dropped_tx += 1
            log.debug("serial write error: %s", exc)
            return
        if n < len(data):
            self._queue_tx(data[n:])

    def _queue_tx(self, data: bytes) -> None:
        if len(self._tx) > (1 << 20):  # a stalled line: drop rather than grow without bound
            self.dropped_tx += 1
            return
        self._tx += data
        if not self._writer_on and self._loop is not None and self._fd is not None:
            self._loop.add_writer(self._fd, self._on_writable)
            self._writer_on = True

    def _on_writable(self) -> None:
        if self._fd is None:
            return
        try:
            n = os.write(self._fd, self._tx)
        except BlockingIOError:
            return
        except OSError:
            n = len(self._tx)
            self.dropped_tx += 1
        del self._tx[:n]
        if not self._tx and self._loop is not None:
            self._loop.remove_writer(self._fd)
            self._writer_on = False

    def _close_impl(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            if self._loop is not None:
                self._loop.remove_reader(fd)
                if self._writer_on:
                    self._loop.remove_writer(fd)
            if self._own_fd:
                os.close(fd)


# ---------------------------------------------------------------------------------------
# TCP server, one client at a time
# ---------------------------------------------------------------------------------------
class TcpInTransport(Transport):
    """``tcpin``: listen; the newest client replaces the previous one."""

    kind = "tcpin"

    def __init__(self, url: LinkUrl) -> None:
        super().__init__()
        self.url = url
        self._server: asyncio.Server | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def open(self) -> None:
        try:
            self._server = await asyncio.start_server(self._on_client, self.url.host, self.url.port)
        except OSError as exc:
            raise TransportError(f"{self.url}: {exc.strerror or exc}") from exc

    @property
    def local_address(self) -> tuple[str, int]:
        assert self._server is not None
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        old, self._writer = self._writer, writer
        if old is not None:
            old.close()
        try:
            while not self._closed:
                data = await reader.read(65536)
                if not data:
                    break
                self.deliver(data)
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            if self._writer is writer:
                self._writer = None
            writer.close()

    def send_nowait(self, data: bytes) -> None:
        if self._closed:
            raise TransportClosed("tcpin transport closed")
        w = self._writer
        if w is None or w.is_closing():
            self.dropped_tx += 1
            return
        if w.transport.get_write_buffer_size() > (1 << 20):
            self.dropped_tx += 1
            return
        self.bytes_tx += len(data)
        w.write(data)

    def _close_impl(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._server is not None:
            self._server.close()


async def open_fd_transport(fd: int, *, close_fd: bool = False) -> SerialTransport:
    """Wrap an already open byte-stream fd (e.g. the master side of a pty) as a transport.

    The fd is switched to non-blocking; it is closed by `close()` only if `close_fd`.
    """
    t = SerialTransport(LinkUrl(scheme="serial", path=f"fd:{fd}", baud=0), own_fd=close_fd)
    t.attach(fd)
    return t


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
