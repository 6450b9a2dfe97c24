"""``tcpin``: a TCP server, one client at a time (the newest replaces the previous one)."""

from __future__ import annotations

import asyncio

from companion.link.transport.base import Transport, TransportClosed, TransportError
from companion.link.url import LinkUrl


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
