"""A serial device in raw mode (termios on the fd, so a pty works too), and any already open
byte-stream fd wrapped the same way."""

from __future__ import annotations

import asyncio
import logging
import os
import termios
import tty

from companion.link.transport.base import Transport, TransportClosed, TransportError
from companion.link.url import LinkUrl

log = logging.getLogger("companion.link.transport")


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


async def open_fd_transport(fd: int, *, close_fd: bool = False) -> SerialTransport:
    """Wrap an already open byte-stream fd (e.g. the master side of a pty) as a transport.

    The fd is switched to non-blocking; it is closed by `close()` only if `close_fd`.
    """
    t = SerialTransport(LinkUrl(scheme="serial", path=f"fd:{fd}", baud=0), own_fd=close_fd)
    t.attach(fd)
    return t
