"""The default backend: pymavlink as a pure codec over our own asyncio transports.

pymavlink's `MAVLink` object encodes and parses (MAVLink 2, common dialect); the bytes go
through `companion.link.transport` (UDP, serial, TCP, or the in-memory pair in tests). Every
packet in and out is written to the .tlog, when one is given, exactly as on the wire.

Commands return the first COMMAND_ACK's result; callers judge the outcome by the heartbeat
(see companion.link.backend).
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
from companion.link.tlog import TlogWriter
from companion.link.transport import Transport, TransportClosed, TransportError, open_transport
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
    ) -> None:
        super().__init__(vehicle_sysid, vehicle_compid)
        if url is None and transport is None:
            raise ValueError("PymavlinkBackend needs a url or a transport")
        self.url = url
        self.transport = transport
        self._own_transport = transport is None
        self.tlog = tlog
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self._ack_waiters: dict[int, list[asyncio.Future[int]]] = {}
        self.rx_messages = 0
        self.rx_bad = 0
        self._t0_mono = time.monotonic()

    # --- lifecycle -------------------------------------------------------------------------

    async def open(self) -> None:
        if self.transport is None:
            assert self.url is not None
            try:
                self.transport = await open_transport(self.url)
            except (UrlError, TransportError) as exc:
                raise BackendError(f"--connect: {exc}") from exc

    async def close(self) -> None:
        if self.transport is not None and self._own_transport:
            self.transport.close()

    def link_errors(self) -> dict[str, int]:
        t = self.transport
        return {
            "bad packets": self.rx_bad,
            "rx dropped": getattr(t, "dropped_rx", 0),
            "tx dropped": getattr(t, "dropped_tx", 0),
        }

    # --- receive ---------------------------------------------------------------------------

    async def run(self) -> None:
        assert self.transport is not None
        parse = self._mav.parse_buffer
        while True:
            try:
                data = await self.transport.recv()
            except TransportClosed as exc:
                raise BackendError(f"link closed: {exc}") from exc
            t_rx = time.monotonic()
            try:
                msgs = parse(data)
            except mavlink.MAVError:
                self.rx_bad += 1
                continue
            if not msgs:
                continue
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.rx_bad += 1
                    continue
                self.rx_messages += 1
                if self.tlog is not None:
                    self.tlog.write(msg.get_msgbuf())
                if msg.get_type() == "COMMAND_ACK":
                    self._on_ack(msg)
                self._dispatch(msg, t_rx)
            self.on_batch_end()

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
        buf = msg.pack(self._mav)
        try:
            self.transport.send_nowait(buf)
        except TransportClosed as exc:
            raise BackendError(f"link closed: {exc}") from exc
        if self.tlog is not None:
            self.tlog.write(buf)

    async def send_heartbeat(self) -> None:
        self._send(self._mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 4))

    async def send_attitude_target(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> None:
        self.send_attitude_target_nowait(sp, time_boot_ms)

    def send_attitude_target_nowait(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> None:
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

    async def command_long(self, command: int, params: list[float], timeout_s: float = 1.0) -> int:
        """Send COMMAND_LONG; return the first ACK's result or RESULT_TIMEOUT.

        Resent (confirmation += 1) up to 3 times within the timeout when no ACK arrives."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[int] = loop.create_future()
        self._ack_waiters.setdefault(command, []).append(fut)
        tries = 3
        try:
            for confirmation in range(tries):
                self._send(
                    self._mav.command_long_encode(
                        self.vehicle_sysid, self.vehicle_compid, command, confirmation, *p
                    )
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
