"""The in-memory pair: two connected ends in one process (the tests' twin of a UDP link)."""

from __future__ import annotations

from companion.link.transport.base import Transport, TransportClosed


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
