"""UDP: ``udpin`` (listen) and ``udpout`` (send to a fixed address), with peer locking (the
package docstring says which peer each answers)."""

from __future__ import annotations

import asyncio
import logging
import socket
from typing import Any

from companion.link.transport.base import Transport, TransportClosed, TransportError
from companion.link.url import LinkUrl

log = logging.getLogger("companion.link.transport")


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
