"""Byte-exact MAVLink 2 encoding of the telemetry burst without pymavlink message objects."""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

__all__ = ["FastPack", "Writer"]


class Writer:
    """File-like sink for pymavlink: each packed message goes to the server's output path."""

    def __init__(self, out: Callable[[bytes], None]) -> None:
        self.write = out


_HDR2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_mcrf4xx: Callable[..., int] | None
try:  # the same CRC pymavlink uses when fastcrc is installed (a dependency)
    from fastcrc.crc16 import mcrf4xx as _fast_crc

    _mcrf4xx = _fast_crc
except ImportError:  # pragma: no cover - fall back on pymavlink's own CRC
    _mcrf4xx = None


class FastPack:
    """Encode one numeric message type exactly as ``mav.send(mav.<msg>_encode(...))`` would (MAVLink
    2, unsigned, same sequence counter), without building a pymavlink message object: the
    telemetry burst is the simulator's hottest path. Arguments in the declaration order of
    pymavlink's ``*_encode``; ``tests/test_sitl_units.py`` checks the bytes against pymavlink."""

    __slots__ = ("_cls", "_extra", "_id_hi", "_id_lo", "_plan", "_st", "mav")

    def __init__(self, mav: Any, cls: Any) -> None:
        if "s" in cls.unpacker.format or "c" in cls.unpacker.format:
            raise ValueError(f"{cls.msgname}: char fields are not supported by the fast packer")
        self.mav = mav
        self._cls = cls
        self._st = cls.unpacker
        self._plan = tuple(
            (cls.fieldnames.index(name), cls.array_lengths[i] > 0)
            for i, name in enumerate(cls.ordered_fieldnames)
        )
        self._id_lo, self._id_hi = cls.id & 0xFFFF, cls.id >> 16
        self._extra = bytes([cls.crc_extra])

    def send(self, *args: Any) -> None:
        mav = self.mav
        crc16 = _mcrf4xx
        if mav.signing.sign_outgoing or crc16 is None:  # signed frames: pymavlink signs them
            mav.send(self._cls(*args))
            return
        flat: list[Any] = []
        for i, is_array in self._plan:
            if is_array:
                flat.extend(args[i])
            else:
                flat.append(args[i])
        payload = self._st.pack(*flat)
        # MAVLink 2 strips trailing zero bytes from the payload (at least one byte stays)
        body = payload.rstrip(b"\0") or payload[:1]
        seq = mav.seq
        hdr = _HDR2.pack(253, len(body), 0, 0, seq, mav.srcSystem, mav.srcComponent, self._id_lo, self._id_hi)
        crc = crc16(self._extra, crc16(body, crc16(hdr[1:])))
        buf = hdr + body + _CRC.pack(crc)
        mav.seq = (seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        mav.file.write(buf)
