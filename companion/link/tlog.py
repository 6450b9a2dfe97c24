"""A telemetry log (.tlog) of every MAVLink packet in and out, in the format QGroundControl and
pymavlink's `mavlogdump.py` read: for each packet, an 8-byte big-endian timestamp in
microseconds since the Unix epoch, then the raw packet bytes exactly as on the wire.

The file is flushed at most `flush_interval_s` (default 0.1 s) after a write, so an interrupt or
a crash loses at most the last 0.1 s; `close()` flushes and closes, and is idempotent. No
asyncio, no MAVLink parsing here: callers hand in complete packets.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append-only .tlog writer. `write(packet)` stamps with the wall clock unless `t_unix_s` is given."""

    def __init__(self, path: str | Path, flush_interval_s: float = 0.1) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.packets_written = 0

    @property
    def closed(self) -> bool:
        return self._fh is None

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is None or not packet:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        self._fh.write(_TS.pack(int(t * 1e6)))
        self._fh.write(packet)
        self.packets_written += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._fh.flush()
            self._last_flush = now

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._fh is not None:
            try:
                self._fh.flush()
            finally:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_tlog(path: str | Path) -> list[tuple[float, bytes]]:
    """Split a .tlog written by TlogWriter into (t_unix_s, packet) pairs (for tests and tools).

    Packets are delimited by their MAVLink v1/v2 header length fields.
    """
    data = Path(path).read_bytes()
    out: list[tuple[float, bytes]] = []
    i = 0
    while i + 8 < len(data):
        (t_us,) = _TS.unpack_from(data, i)
        i += 8
        magic = data[i]
        if magic == 0xFD:  # v2: stx len incompat compat seq sys comp msgid(3) payload crc(2) [sig 13]
            length = data[i + 1]
            signed = data[i + 2] & 0x01
            n = 10 + length + 2 + (13 if signed else 0)
        elif magic == 0xFE:  # v1: stx len seq sys comp msgid payload crc(2)
            n = 6 + data[i + 1] + 2
        else:
            raise ValueError(f"{path}: byte {i}: not a MAVLink packet start (0x{magic:02x})")
        out.append((t_us / 1e6, data[i : i + n]))
        i += n
    return out
