"""MAVLink 2 message signing on the companion side: the key file, timestamps, verification.

The protocol (MAVLink 2 signing): a signed frame sets incompat flag 0x01 and carries a 13-byte
trailer: link_id (u8), timestamp (48 bit, 10 µs units since 2015-01-01 00:00 UTC) and the first
6 bytes of SHA-256(key[32] + header + payload + CRC + link_id + timestamp). Timestamps rise
per stream (link_id, sysid, compid); a receiver rejects a stream's timestamp that does not rise
(a replay) and a new stream more than one minute behind its own clock.

Verification is done here rather than by pymavlink's parser because pymavlink records a
stream's timestamp before it compares the signature: one forged frame with a future timestamp
would then make every genuine frame of that stream look like a replay. `SignatureVerifier`
checks the signature first and only lets authentic frames move a stream's timestamp.

The key file is exactly 32 raw bytes (`companion keygen` writes one with mode 0600). A key
readable or writable by other users is refused; one the group can access is accepted with a
warning (`SigningKey.warnings`), since shared-group deployments exist.

Pure apart from reading the key file: no sockets, no asyncio.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from dataclasses import dataclass, field
from typing import Any

from companion.errors import CargoDqError

KEY_LEN = 32
SIGNATURE_TRAILER_LEN = 13  # link_id (1) + timestamp (6) + signature (6)
MAVLINK_IFLAG_SIGNED = 0x01
MAVLINK2_MARKER = 0xFD
EPOCH_2015_UNIX_S = 1420070400
TIMESTAMP_UNITS_PER_S = 100_000  # 10 µs units
NEW_STREAM_MAX_BEHIND = 60 * TIMESTAMP_UNITS_PER_S  # one minute, as the protocol says

# Accepted unsigned even when signing is required, as PX4 does: a telemetry radio cannot sign
# its own RADIO_STATUS; ADSB_VEHICLE and COLLISION come from receivers outside the keyed link.
UNSIGNED_ALLOWED_MSG_IDS = frozenset({109, 246, 247})

# verdicts of SignatureVerifier.check
SIG_OK = "ok"
SIG_UNSIGNED = "unsigned"
SIG_BAD = "bad_signature"
SIG_REPLAY = "replay"


class SigningError(CargoDqError):
    """A key file that cannot be used, or a signing option that does not make sense."""


@dataclass(frozen=True, slots=True)
class SigningKey:
    """A validated 32-byte secret key and where it came from (the key is kept out of repr)."""

    secret: bytes = field(repr=False)
    path: str
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class SigningOptions:
    """What a backend needs: the key, whether unsigned vehicle/load messages are dropped
    (`require`), and the link id stamped on outgoing frames."""

    key: SigningKey
    require: bool
    link_id: int = 0


def timestamp_now(unix_s: float | None = None) -> int:
    """The signing timestamp for wall-clock time `unix_s` (now by default), 10 µs units since
    2015-01-01; 0 for a clock set before 2015."""
    t = time.time() if unix_s is None else unix_s
    return max(0, int((t - EPOCH_2015_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def load_key(path: str | os.PathLike[str]) -> SigningKey:
    """Read and validate a key file; `SigningError` (one line naming the file) when it is
    missing, not a regular file, accessible by other users, or not exactly 32 bytes."""
    name = os.fspath(path)
    try:
        st = os.stat(name)
    except OSError as exc:
        raise SigningError(f"cannot read the signing key: {exc.strerror or exc}", file=name) from exc
    if not stat.S_ISREG(st.st_mode):
        raise SigningError("the signing key is not a regular file", file=name)
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o007:
        raise SigningError(
            f"the signing key is accessible by other users (mode {mode:04o}); run chmod 600 on it",
            file=name,
        )
    warnings: tuple[str, ...] = ()
    if mode & 0o070:
        warnings = (f"{name}: the signing key is accessible by its group (mode {mode:04o}); chmod 600 it",)
    try:
        with open(name, "rb") as fh:
            secret = fh.read(KEY_LEN + 1)
    except OSError as exc:
        raise SigningError(f"cannot read the signing key: {exc.strerror or exc}", file=name) from exc
    if len(secret) != KEY_LEN:
        what = f"more than {KEY_LEN}" if len(secret) > KEY_LEN else str(len(secret))
        raise SigningError(
            f"a signing key is exactly {KEY_LEN} bytes, this file has {what} (companion keygen makes one)",
            file=name,
        )
    return SigningKey(secret, name, warnings)


def signing_options(
    key_path: str | os.PathLike[str] | None, require: bool, link_id: int = 0
) -> SigningOptions | None:
    """The one call the app makes for `link.signing` / `--signing-key`: None when signing is off,
    else the validated options; `SigningError` for a bad key file or `require` without a key."""
    if key_path is None:
        if require:
            raise SigningError("require_signing needs a key file (signing_key_path / --signing-key)")
        return None
    if not 0 <= link_id <= 255:
        raise SigningError(f"link_id {link_id} must be 0..255")
    return SigningOptions(load_key(key_path), require, link_id)


def write_new_key(path: str | os.PathLike[str], *, force: bool = False) -> None:
    """Write 32 random bytes to `path` with mode 0600; refuse to replace an existing file unless
    `force` (then the old file is replaced atomically, never left half written)."""
    name = os.fspath(path)
    secret = os.urandom(KEY_LEN)
    if not force:
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError as exc:
            raise SigningError(
                "exists; pass --force to replace it (the old key stops working)", file=name
            ) from exc
        except OSError as exc:
            raise SigningError(f"cannot create: {exc.strerror or exc}", file=name) from exc
        _write_all(fd, secret, name)
        return
    tmp = f"{name}.tmp-{os.getpid()}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise SigningError(f"cannot create: {exc.strerror or exc}", file=name) from exc
    _write_all(fd, secret, tmp)
    try:
        os.replace(tmp, name)
    except OSError as exc:
        os.unlink(tmp)
        raise SigningError(f"cannot replace: {exc.strerror or exc}", file=name) from exc


def _write_all(fd: int, data: bytes, name: str) -> None:
    try:
        os.fchmod(fd, 0o600)  # the umask cannot widen it, but a pre-set ACL default might
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    except OSError as exc:
        raise SigningError(f"cannot write: {exc.strerror or exc}", file=name) from exc
    finally:
        os.close(fd)


VERIFIED_ATTR = "signature_verified"


def mark_verified(msg: Any) -> None:
    """Tag a decoded message whose signature `SignatureVerifier` accepted (pymavlink's own flag
    reflects only its own check, which the decoder does not run)."""
    setattr(msg, VERIFIED_ATTR, True)


def signature_verified(msg: Any) -> bool:
    return getattr(msg, VERIFIED_ATTR, False) is True


def frame_is_signed(frame: bytes) -> bool:
    return len(frame) > 2 and frame[0] == MAVLINK2_MARKER and bool(frame[2] & MAVLINK_IFLAG_SIGNED)


def frame_signature(secret: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte signature of a frame given everything up to and including the timestamp."""
    return hashlib.sha256(secret + frame_without_signature).digest()[:6]


class SignatureVerifier:
    """Checks the signature and timestamp of received frames against one key.

    `check(frame, sysid, compid)` returns SIG_OK, SIG_UNSIGNED, SIG_BAD or SIG_REPLAY. Only frames
    with a good signature update a stream's last timestamp and the verifier's clock (the newest
    authentic timestamp seen or the wall clock, whichever is later), so frames without the key
    cannot poison either."""

    def __init__(self, secret: bytes, clock_units: int | None = None) -> None:
        if len(secret) != KEY_LEN:
            raise SigningError(f"a signing key is exactly {KEY_LEN} bytes")
        self._secret = secret
        self._streams: dict[tuple[int, int, int], int] = {}
        self._clock_floor = clock_units

    def _now(self) -> int:
        now = timestamp_now()
        return now if self._clock_floor is None else max(now, self._clock_floor)

    def check(self, frame: bytes, sysid: int, compid: int) -> str:
        if not frame_is_signed(frame):
            return SIG_UNSIGNED
        if len(frame) < 12 + SIGNATURE_TRAILER_LEN:
            return SIG_BAD
        trailer = frame[-SIGNATURE_TRAILER_LEN:]
        if frame_signature(self._secret, frame[:-6]) != trailer[7:]:
            return SIG_BAD
        link_id = trailer[0]
        ts = int.from_bytes(trailer[1:7], "little")
        key = (link_id, sysid, compid)
        last = self._streams.get(key)
        if last is not None:
            if ts <= last:
                return SIG_REPLAY
        elif ts + NEW_STREAM_MAX_BEHIND < self._now():
            return SIG_REPLAY
        self._streams[key] = ts
        if self._clock_floor is None or ts > self._clock_floor:
            self._clock_floor = ts
        return SIG_OK
