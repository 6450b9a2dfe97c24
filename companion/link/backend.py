"""The backend interface the offboard app talks to; pymavlink (default) and MAVSDK implement it.

The implementations import this module (the abstract `Backend`, the MAVLink/PX4 constants,
`BackendError`); it imports none of them. Selection by name is `companion.link.backend_registry`.

A backend owns one link to one vehicle. It

- runs a receive loop (`run()`, started by the app as a named task) that hands every state
  message to `on_message(msg, t_rx_s)` (pymavlink-like objects: `get_type()`, `get_srcSystem()`,
  `get_srcComponent()`, fields as attributes) and keeps `VehicleStatus` from the autopilot's
  HEARTBEAT — the only place where armed state and flight mode are judged (a real PX4 may send
  two COMMAND_ACKs for one command, the first ACCEPTED; the heartbeat is the truth), and calls
  `on_batch_end()` after each received datagram's messages (the app runs the control step it
  triggered there, without waking another task);
- joins chunked STATUSTEXT (same `id`, rising `chunk_seq`) into whole lines (`statustexts`);
- sends SET_ATTITUDE_TARGET (`send_attitude_target`), the GCS heartbeat, and commands
  (arm/disarm, set mode), returning the first COMMAND_ACK's result or TIMEOUT;
- reads parameters (MPC_THR_HOVER) when the autopilot answers PARAM_REQUEST_READ.

Everything here is in MAVLink's frames (NED/FRD); conversion is in companion.link.boundary.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.errors import CargoDqError
from companion.link.boundary import AttitudeTargetNedFrd
from companion.link.transport.base import LinkCounters

log = logging.getLogger(__name__)

# PX4 custom_mode = (main_mode << 16) | (sub_mode << 24)
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_AUTO_LOITER = 3  # "Hold"
PX4_SUB_AUTO_LAND = 6

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
RESULT_TIMEOUT = -1  # no ACK within the timeout

RESULT_NAMES = {
    MAV_RESULT_ACCEPTED: "ACCEPTED",
    MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    MAV_RESULT_DENIED: "DENIED",
    MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    MAV_RESULT_FAILED: "FAILED",
    MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
    RESULT_TIMEOUT: "TIMEOUT",
}

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511

# companion identity: a GCS-type component (PX4 sends STATUSTEXT only to type 6)
COMPANION_SYSID = 246
COMPANION_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8


def px4_mode_name(main_mode: int, sub_mode: int) -> str:
    if main_mode == PX4_MAIN_AUTO:
        return {2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND"}.get(sub_mode, f"AUTO.{sub_mode}")
    return {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}.get(
        main_mode, f"MODE{main_mode}"
    )


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """What the autopilot's last HEARTBEAT said."""

    t_rx_s: float
    armed: bool
    main_mode: int
    sub_mode: int
    system_status: int
    autopilot: int
    vehicle_type: int

    @property
    def offboard(self) -> bool:
        return self.main_mode == PX4_MAIN_OFFBOARD

    @property
    def mode_name(self) -> str:
        return px4_mode_name(self.main_mode, self.sub_mode)


class BackendError(CargoDqError):
    """A link-level failure with one readable line (connection refused, no heartbeat, ...)."""


class StatusTextJoiner:
    """Joins STATUSTEXT chunks (MAVLink 2 `id` / `chunk_seq`) into whole lines."""

    def __init__(self) -> None:
        self._parts: dict[int, list[str]] = {}

    def feed(self, severity: int, text: str, msg_id: int = 0, chunk_seq: int = 0) -> str | None:
        text = text.rstrip("\x00")
        if msg_id == 0:
            return text
        parts = self._parts.setdefault(msg_id, [])
        parts.append(text)
        if len(text) < 50:  # the last chunk is shorter than the 50-character field
            del self._parts[msg_id]
            return "".join(parts)
        return None


class Backend(ABC):
    """Common state and the contract; subclasses do the I/O."""

    name = "abstract"
    # whether the backend can drive a lockstep simulator (every setpoint answered before the
    # simulator steps on); MAVSDK's own loop cannot
    supports_lockstep = True

    def __init__(self, vehicle_sysid: int = 1, vehicle_compid: int = 1) -> None:
        self.vehicle_sysid = vehicle_sysid
        self.vehicle_compid = vehicle_compid
        self.on_message: Callable[[Any, float], None] = lambda msg, t: None
        self.on_statustext: Callable[[int, str], None] = lambda sev, text: None
        # called after the messages of one received datagram (or stream chunk) were dispatched
        self.on_batch_end: Callable[[], None] = lambda: None
        self.status: VehicleStatus | None = None
        self.statustexts: list[str] = []
        self.params: dict[str, float] = {}
        self.sent_setpoints = 0
        # signed frames received while this run has no key (the vehicle would refuse our
        # unsigned commands); stays 0 where the library does not show signing
        self.rx_signed_without_key = 0
        self.autopilot_version: Any = None
        self._status_changed = asyncio.Event()
        self._joiner = StatusTextJoiner()
        self._param_waiters: dict[str, asyncio.Future[float]] = {}

    # --- shared message handling (called by subclasses' receive loops) ---------------------

    def _dispatch(self, msg: Any, t_rx_s: float) -> None:
        kind = msg.get_type()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src_sys != self.vehicle_sysid:
            return
        if kind == "HEARTBEAT" and src_comp == self.vehicle_compid:
            cm = int(msg.custom_mode)
            self.status = VehicleStatus(
                t_rx_s,
                bool(msg.base_mode & 128),
                (cm >> 16) & 0xFF,
                (cm >> 24) & 0xFF,
                msg.system_status,
                msg.autopilot,
                msg.type,
            )
            self._status_changed.set()
            self._status_changed = asyncio.Event()
        elif kind == "STATUSTEXT":
            line = self._joiner.feed(
                msg.severity, _text(msg.text), getattr(msg, "id", 0), getattr(msg, "chunk_seq", 0)
            )
            if line is not None:
                self.statustexts.append(line)
                self.on_statustext(msg.severity, line)
        elif kind == "PARAM_VALUE":
            name = _text(msg.param_id).rstrip("\x00")
            value = param_value(msg.param_value, int(msg.param_type))
            self.params[name] = value
            fut = self._param_waiters.pop(name, None)
            if fut is not None and not fut.done():
                fut.set_result(value)
        elif kind == "AUTOPILOT_VERSION":
            self.autopilot_version = msg
        self.on_message(msg, t_rx_s)

    async def wait_status(self, predicate: Callable[[VehicleStatus], bool], timeout_s: float) -> bool:
        """Wait until a heartbeat satisfies `predicate` (True) or the timeout passes (False)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            if self.status is not None and predicate(self.status):
                return True
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            try:
                async with asyncio.timeout(remaining):
                    await self._status_changed.wait()
            except TimeoutError:
                return self.status is not None and predicate(self.status)

    def link_errors(self) -> dict[str, int]:
        """Counters of link trouble (bad packets, drops); empty when the library hides them."""
        return {}

    def link_counters(self) -> LinkCounters | None:
        """Every frame counted (summary.json's link section); None when the library hides them."""
        return None

    def send_attitude_target_nowait(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> bool:
        """Send the setpoint now, without a coroutine hop (the control loop's hot path), and
        return True; False where the library only sends from a coroutine (then the caller awaits
        `send_attitude_target`)."""
        return False

    def heartbeat_age_s(self) -> float:
        return float("inf") if self.status is None else time.monotonic() - self.status.t_rx_s

    # --- the contract ----------------------------------------------------------------------

    @abstractmethod
    async def open(self) -> None:
        """Open the link; returns once the transport is ready (not necessarily a heartbeat)."""

    @abstractmethod
    async def close(self) -> None: ...

    @abstractmethod
    async def run(self) -> None:
        """Receive loop: runs until cancelled or the link fails (raises BackendError)."""

    @abstractmethod
    async def send_heartbeat(self) -> None:
        """The companion's own 1 Hz heartbeat (GCS type); a no-op where the library sends one."""

    @abstractmethod
    async def send_attitude_target(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> None: ...

    @abstractmethod
    async def arm(self, arm: bool, timeout_s: float = 1.0) -> int:
        """Send arm/disarm; return the first ACK's MAV_RESULT or RESULT_TIMEOUT."""

    @abstractmethod
    async def set_mode(self, main_mode: int, sub_mode: int = 0, timeout_s: float = 1.0) -> int:
        """Send DO_SET_MODE; return the first ACK's MAV_RESULT or RESULT_TIMEOUT."""

    async def read_param(self, name: str, timeout_s: float = 1.0) -> float | None:
        """Read one parameter; None when the autopilot does not answer in time."""
        return self.params.get(name)

    async def request_telemetry(self, rate_hz: float, load_compid: int | None = None) -> None:  # noqa: B027
        """Ask for the state messages (and the load's ODOMETRY from `load_compid`) at the control
        rate with SET_MESSAGE_INTERVAL; optional (fire and forget)."""

    async def set_message_interval(
        self, compid: int, msg_id: int, interval_us: float, timeout_s: float = 1.0
    ) -> int | None:
        """SET_MESSAGE_INTERVAL for one message of component `compid`; the ACK's MAV_RESULT,
        RESULT_TIMEOUT, or None when this backend cannot see ACKs (then only the observed rate
        confirms the request; the default sends what `request_telemetry` sends)."""
        del compid, msg_id, timeout_s
        await self.request_telemetry(1e6 / interval_us)
        return None

    async def __aenter__(self) -> Backend:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


_INT_PARAM_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}  # MAV_PARAM_TYPE_*


def param_value(raw: float, param_type: int) -> float:
    """PX4 sends integer parameters byte-wise in the float field (PARAM_VALUE.param_value)."""
    fmt = _INT_PARAM_TYPES.get(param_type)
    if fmt is None:
        return float(raw)
    b = struct.pack("<f", raw)
    return float(struct.unpack(fmt, b[: struct.calcsize(fmt)])[0])


def _text(v: Any) -> str:
    if isinstance(v, bytes | bytearray):
        return bytes(v).decode("utf-8", "replace")
    return str(v)

