"""The default backend: pymavlink as a pure codec over our own asyncio transports.

pymavlink's `MAVLink` object encodes and parses (MAVLink 2, common dialect); the bytes go
through `companion.link.transport` (UDP, serial, TCP, or the in-memory pair in tests). Every
packet in and out is written to the .tlog, when one is given, exactly as on the wire.

Commands return the first COMMAND_ACK's result; callers judge the outcome by the heartbeat
(see companion.link.backend).

Link hygiene (docs/security.md):
- UDP transports are opened with peer locking: ``udpout`` talks to and hears only the configured
  address; on ``udpin`` nothing is dispatched or sent until a HEARTBEAT of the configured vehicle
  (sysid/compid; signed when signing is required) names the autopilot's address, and datagrams
  from other addresses are then dropped and counted, except the `extra_sources` the caller
  trusts for reading (e.g. a motion-capture bridge sending the load's ODOMETRY).
- One parser decodes, another encodes; on datagram transports the decoder is reset before each
  datagram, so a partial frame (the 2-byte ``fd ff`` flood) cannot swallow the next datagrams.
- Signing (`signing_key_path`, `require_signing`): every frame sent is signed; received frames
  are verified by `companion.link.signing.SignatureVerifier`. Badly signed and replayed frames
  are always dropped; unsigned ones too when signing is required (except the few PX4 also
  accepts unsigned, e.g. RADIO_STATUS). Everything is counted in `link_counters()`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion.link.backend import (
    COMPANION_COMPID,
    COMPANION_SYSID,
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_TYPE_GCS,
    RESULT_TIMEOUT,
    Backend,
    BackendError,
)
from companion.link.boundary import AttitudeTargetNedFrd
from companion.link.signing import (
    SIG_BAD,
    SIG_OK,
    SIG_REPLAY,
    UNSIGNED_ALLOWED_MSG_IDS,
    SignatureVerifier,
    SigningError,
    SigningOptions,
    frame_is_signed,
    mark_verified,
    signing_options,
    timestamp_now,
)
from companion.link.tlog import TlogWriter
from companion.link.transport import (
    LinkCounters,
    Transport,
    TransportClosed,
    TransportError,
    UdpTransport,
    open_transport,
)
from companion.link.url import UrlError

log = logging.getLogger(__name__)

STATE_MESSAGE_IDS = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink.MAVLINK_MSG_ID_ODOMETRY,
)


class PymavlinkBackend(Backend):
    name = "pymavlink"

    def __init__(
        self,
        url: str | None = None,
        *,
        transport: Transport | None = None,
        tlog: TlogWriter | None = None,
        vehicle_sysid: int = 1,
        vehicle_compid: int = 1,
        sysid: int = COMPANION_SYSID,
        compid: int = COMPANION_COMPID,
        signing_key_path: str | None = None,
        require_signing: bool = False,
        signing_link_id: int = 0,
        extra_sources: tuple[tuple[str, int], ...] = (),
    ) -> None:
        super().__init__(vehicle_sysid, vehicle_compid)
        if url is None and transport is None:
            raise ValueError("PymavlinkBackend needs a url or a transport")
        self.url = url
        self.transport = transport
        self._own_transport = transport is None
        self.tlog = tlog
        self.extra_sources = extra_sources
        try:
            self.signing: SigningOptions | None = signing_options(
                signing_key_path, require_signing, signing_link_id
            )
        except SigningError as exc:
            raise BackendError(f"signing: {exc}") from exc
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)  # encoder
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)  # decoder
        self._rx.robust_parsing = True
        self._verifier: SignatureVerifier | None = None
        if self.signing is not None:
            self._mav.signing.secret_key = self.signing.key.secret
            self._mav.signing.sign_outgoing = True
            self._mav.signing.link_id = self.signing.link_id
            self._mav.signing.timestamp = timestamp_now()
            self._verifier = SignatureVerifier(self.signing.key.secret)
        self._ack_waiters: dict[int, list[asyncio.Future[int]]] = {}
        self.rx_messages = 0
        self.rx_bad = 0
        self.tx_messages = 0
        self.rx_bad_crc = 0
        self.rx_bad_signature = 0
        self.rx_unsigned_rejected = 0
        self.rx_replay_rejected = 0
        self.rx_before_lock = 0  # frames ignored on udpin before the autopilot was found
        self._t0_mono = time.monotonic()

    # --- lifecycle -------------------------------------------------------------------------

    async def open(self) -> None:
        if self.transport is None:
            assert self.url is not None
            try:
                self.transport = await open_transport(self.url, lock_peer=True)
            except (UrlError, TransportError) as exc:
                raise BackendError(f"--connect: {exc}") from exc
        t = self.transport
        if isinstance(t, UdpTransport):
            for host, port in self.extra_sources:
                t.allow_source(host, port)

    async def close(self) -> None:
        if self.transport is not None and self._own_transport:
            self.transport.close()

    def link_errors(self) -> dict[str, int]:
        c = self.link_counters()
        return {
            "bad packets": self.rx_bad,
            "bad CRC": c.bad_crc,
            "foreign datagrams": c.rejected_foreign,
            "bad signature": c.bad_signature,
            "unsigned rejected": c.unsigned_rejected,
            "replays rejected": c.replay_rejected,
            "rx dropped": c.rx_dropped,
            "tx dropped": c.tx_dropped,
        }

    def link_counters(self) -> LinkCounters:
        t = self.transport
        return LinkCounters(
            sent=self.tx_messages,
            received=self.rx_messages,
            rejected_foreign=0 if t is None else t.rejected_foreign,
            bad_crc=self.rx_bad_crc,
            bad_signature=self.rx_bad_signature,
            unsigned_rejected=self.rx_unsigned_rejected,
            replay_rejected=self.rx_replay_rejected,
            rx_dropped=0 if t is None else t.dropped_rx,
            tx_dropped=0 if t is None else t.dropped_tx,
        )

    # --- receive ---------------------------------------------------------------------------

    async def run(self) -> None:
        assert self.transport is not None
        transport = self.transport
        rx = self._rx
        parse = rx.parse_buffer
        per_datagram = transport.datagram
        pending_lock = isinstance(transport, UdpTransport) and transport.lock_peer and not transport.locked
        while True:
            try:
                data, addr = await transport.recv_datagram()
            except TransportClosed as exc:
                raise BackendError(f"link closed: {exc}") from exc
            t_rx = time.monotonic()
            if per_datagram:
                # a frame never spans datagrams: forget what the previous one left open
                if rx.buf_len() > 0:
                    self.rx_bad += 1
                rx.buf = bytearray()
                rx.buf_index = 0
                rx.expected_length = mavlink.HEADER_LEN_V1 + 2
                rx.have_prefix_error = False
            try:
                msgs = parse(data)
            except mavlink.MAVError:
                self.rx_bad += 1
                continue
            if not msgs:
                continue
            accepted = [m for m in msgs if self._accept(m)]
            if pending_lock:
                assert isinstance(transport, UdpTransport)
                if not any(self._is_vehicle_heartbeat(m) for m in accepted):
                    self.rx_before_lock += len(accepted)
                    continue
                transport.lock(addr)
                pending_lock = False
                log.info("link locked to the autopilot at %s:%d", addr[0], addr[1])
            for msg in accepted:
                self.rx_messages += 1
                if self.tlog is not None:
                    self.tlog.write(msg.get_msgbuf())
                if msg.get_type() == "COMMAND_ACK":
                    self._on_ack(msg)
                self._dispatch(msg, t_rx)
            self.on_batch_end()

    def _accept(self, msg: Any) -> bool:
        """Whether a decoded frame may be dispatched; counts why not."""
        if msg.get_type() == "BAD_DATA":
            self.rx_bad += 1
            if "CRC" in str(getattr(msg, "reason", "")):
                self.rx_bad_crc += 1
            return False
        if self._verifier is None or self.signing is None:
            if frame_is_signed(msg.get_msgbuf()):
                self.rx_signed_without_key += 1  # the vehicle signs: it will refuse our frames
            return True
        verdict = self._verifier.check(bytes(msg.get_msgbuf()), msg.get_srcSystem(), msg.get_srcComponent())
        if verdict == SIG_OK:
            mark_verified(msg)
            return True
        if verdict == SIG_BAD:
            self.rx_bad_signature += 1
            return False
        if verdict == SIG_REPLAY:
            self.rx_replay_rejected += 1
            return False
        if not self.signing.require or msg.get_msgId() in UNSIGNED_ALLOWED_MSG_IDS:
            return True
        self.rx_unsigned_rejected += 1
        return False

    def _is_vehicle_heartbeat(self, msg: Any) -> bool:
        return bool(
            msg.get_type() == "HEARTBEAT"
            and msg.get_srcSystem() == self.vehicle_sysid
            and msg.get_srcComponent() == self.vehicle_compid
            and msg.autopilot != MAV_AUTOPILOT_INVALID  # an autopilot's, not a GCS's
        )

    def _on_ack(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.vehicle_sysid:
            return
        waiters = self._ack_waiters.get(msg.command)
        if waiters:
            fut = waiters.pop(0)
            if not fut.done():
                fut.set_result(int(msg.result))

    # --- send ------------------------------------------------------------------------------

    def _send(self, msg: Any) -> None:
        assert self.transport is not None
        mav = self._mav
        if mav.signing.sign_outgoing:
            # keep the timestamp on the wall clock: pymavlink only adds 1 per frame, and a
            # receiver refuses a new stream more than a minute behind its own clock
            mav.signing.timestamp = max(mav.signing.timestamp, timestamp_now())
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        try:
            self.transport.send_nowait(buf)
        except TransportClosed as exc:
            raise BackendError(f"link closed: {exc}") from exc
        self.tx_messages += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    async def send_setup_signing(self, secret: bytes, initial_timestamp: int) -> None:
        """Send SETUP_SIGNING (the key in clear: only over a link the user trusts)."""
        self._send(
            self._mav.setup_signing_encode(
                self.vehicle_sysid, self.vehicle_compid, list(secret), initial_timestamp
            )
        )

    async def send_heartbeat(self) -> None:
        self._send(self._mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 4))

    async def send_attitude_target(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> None:
        self.send_attitude_target_nowait(sp, time_boot_ms)

    def send_attitude_target_nowait(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> bool:
        """Same as send_attitude_target without a coroutine hop (the control loop's hot path)."""
        q = sp.quat_ned_frd_wxyz
        r = sp.body_rate_frd_rad_s
        self._send(
            self._mav.set_attitude_target_encode(
                time_boot_ms & 0xFFFFFFFF,
                self.vehicle_sysid,
                self.vehicle_compid,
                sp.type_mask,
                [q[0], q[1], q[2], q[3]],
                r[0],
                r[1],
                r[2],
                sp.thrust_norm,
            )
        )
        self.sent_setpoints += 1
        return True

    async def command_long(
        self, command: int, params: list[float], timeout_s: float = 1.0, compid: int | None = None
    ) -> int:
        """Send COMMAND_LONG (to the autopilot, or component `compid` of the vehicle); return the
        first ACK's result or RESULT_TIMEOUT.

        Resent (confirmation += 1) up to 3 times within the timeout when no ACK arrives."""
        target = self.vehicle_compid if compid is None else compid
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[int] = loop.create_future()
        self._ack_waiters.setdefault(command, []).append(fut)
        tries = 3
        try:
            for confirmation in range(tries):
                self._send(
                    self._mav.command_long_encode(self.vehicle_sysid, target, command, confirmation, *p)
                )
                try:
                    async with asyncio.timeout(timeout_s / tries):
                        return await asyncio.shield(fut)
                except TimeoutError:
                    continue
            return RESULT_TIMEOUT
        finally:
            waiters = self._ack_waiters.get(command, [])
            if fut in waiters:
                waiters.remove(fut)

    async def arm(self, arm: bool, timeout_s: float = 1.0) -> int:
        return await self.command_long(MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if arm else 0.0], timeout_s)

    async def set_mode(self, main_mode: int, sub_mode: int = 0, timeout_s: float = 1.0) -> int:
        base = 1.0 + (128.0 if self.status is not None and self.status.armed else 0.0)
        return await self.command_long(
            MAV_CMD_DO_SET_MODE, [base, float(main_mode), float(sub_mode)], timeout_s
        )

    async def read_param(self, name: str, timeout_s: float = 1.0) -> float | None:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[float] = loop.create_future()
        self._param_waiters[name] = fut
        try:
            for _ in range(3):
                self._send(
                    self._mav.param_request_read_encode(
                        self.vehicle_sysid, self.vehicle_compid, name.encode("ascii"), -1
                    )
                )
                try:
                    async with asyncio.timeout(timeout_s / 3):
                        return await asyncio.shield(fut)
                except TimeoutError:
                    continue
            return None
        finally:
            self._param_waiters.pop(name, None)

    async def set_message_interval(
        self, compid: int, msg_id: int, interval_us: float, timeout_s: float = 1.0
    ) -> int | None:
        return await self.command_long(
            MAV_CMD_SET_MESSAGE_INTERVAL, [float(msg_id), float(interval_us)], timeout_s, compid
        )

    async def request_telemetry(self, rate_hz: float, load_compid: int | None = None) -> None:
        interval_us = 1e6 / rate_hz
        targets = [(self.vehicle_compid, msg_id) for msg_id in STATE_MESSAGE_IDS]
        if load_compid is not None:
            targets.append((load_compid, mavlink.MAVLINK_MSG_ID_ODOMETRY))
        for compid, msg_id in targets:
            self._send(
                self._mav.command_long_encode(
                    self.vehicle_sysid,
                    compid,
                    MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    float(msg_id),
                    interval_us,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
            )
