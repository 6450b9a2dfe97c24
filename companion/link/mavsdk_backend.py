"""The MAVSDK backend (`--backend mavsdk`): handshake, commands and setpoints through MAVSDK 4.x.

- Connection and discovery: `Mavsdk(GROUND_STATION)`, `add_any_connection(url)` (the same URL
  grammar as ours: udpin://, udpout://, serial://, tcpin://), `first_autopilot()`. MAVSDK sends
  its own GCS heartbeat, so `send_heartbeat` is a no-op.
- Setpoints: `OffboardAsync.set_attitude(Attitude(roll_deg, pitch_deg, yaw_deg, thrust))` — the
  quaternion (FRD→NED) becomes ZYX Euler angles in NED, thrust is our already-clamped 0..1
  value (MAVSDK does not clamp). MAVSDK re-sends the last setpoint every 50 ms until the next
  call; its `time_boot_ms` is its own, so a lockstep simulator cannot be driven by it
  (`supports_lockstep = False`; the bundled simulator runs in real time with this backend).
- Commands: arm → `action.arm()`, OFFBOARD → `offboard.start()`, Hold → `action.hold()`,
  Land → `action.land()`; errors are mapped back to MAV_RESULT codes; the app judges the
  outcome by the heartbeat as with pymavlink.
- State intake (the documented choice): **MAVSDK's raw-message interface** (the MavlinkDirect
  plugin), one subscription to every message; each message's JSON fields become a
  pymavlink-like object handed to the same `StateIntake` as the pymavlink backend (vehicle
  ATTITUDE_QUATERNION / LOCAL_POSITION_NED / ODOMETRY and the load's ODOMETRY from its own
  component), so both backends share one conversion path and no second socket is needed (two
  sockets on one UDP port fail silently). The telemetry plugin's cached values are not used:
  `velocity_ned` is quantised to cm/s and the load is not a "system" MAVSDK models.
- .tlog: MAVSDK does not expose raw bytes, so incoming messages are re-encoded with pymavlink
  from their fields (same content, MAVSDK's sequence numbers lost), and each set_attitude call
  is logged as the SET_ATTITUDE_TARGET it asks for (MAVSDK's 20 Hz re-sends are not logged).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.quaternion import Quaternion
from companion.link.backend import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    RESULT_TIMEOUT,
    Backend,
    BackendError,
)
from companion.link.boundary import AttitudeTargetNedFrd
from companion.link.tlog import TlogWriter

log = logging.getLogger(__name__)


class _DirectMessage:
    """A MAVSDK MavlinkDirect message as a pymavlink-like object (fields as attributes)."""

    def __init__(self, name: str, sysid: int, compid: int, fields: dict[str, Any]) -> None:
        self.__dict__.update(fields)
        self._name, self._sys, self._comp = name, sysid, compid

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:
        return self._sys

    def get_srcComponent(self) -> int:
        return self._comp


def _fix(v: Any) -> Any:
    # JSON has no NaN: MAVSDK writes null
    if v is None:
        return math.nan
    if isinstance(v, list):
        return [_fix(x) for x in v]
    return v


def _map_error(exc: Exception) -> int:
    name = str(
        getattr(getattr(exc, "_result", None), "result", "") or getattr(exc, "result", "") or exc
    ).upper()
    if "TIMEOUT" in name:
        return RESULT_TIMEOUT
    if "TEMPORARILY" in name or "BUSY" in name:
        return MAV_RESULT_TEMPORARILY_REJECTED
    if "DENIED" in name or "REJECTED" in name:
        return MAV_RESULT_DENIED
    if "UNSUPPORTED" in name:
        return MAV_RESULT_UNSUPPORTED
    return MAV_RESULT_FAILED


class MavsdkBackend(Backend):
    name = "mavsdk"
    supports_lockstep = False

    def __init__(
        self,
        url: str,
        *,
        tlog: TlogWriter | None = None,
        vehicle_sysid: int = 1,
        vehicle_compid: int = 1,
        discovery_timeout_s: float = 10.0,
        param_budget_s: float = 10.0,
        signing_key_path: str | None = None,
        require_signing: bool = False,
    ) -> None:
        if signing_key_path is not None or require_signing:
            # MAVSDK (C++ core, so MAVSDK-Python too) has no MAVLink 2 signing
            raise BackendError(
                "--backend mavsdk cannot sign MAVLink (MAVSDK has no signing): use --backend pymavlink"
            )
        super().__init__(vehicle_sysid, vehicle_compid)
        self.url = url
        self.tlog = tlog
        self.discovery_timeout_s = discovery_timeout_s
        self._mavsdk: Any = None
        self._system: Any = None
        self._offboard: Any = None
        self._action: Any = None
        self._param: Any = None
        # the parameter list, read once (see read_param)
        self.param_budget_s = param_budget_s
        self._params: dict[str, float] | None = None
        self._params_task: asyncio.Future[dict[str, float] | None] | None = None
        self._params_deadline = 0.0
        self._direct: Any = None
        self._encoders: dict[tuple[int, int], Any] = {}
        self._tx = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)  # MAVSDK's GCS identity
        self.tlog_reencode_failures = 0

    async def open(self) -> None:
        import mavsdk
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync

        mavsdk.log_subscribe(lambda *a: True)  # MAVSDK logs to stderr in colour otherwise
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self._mavsdk.__aenter__()
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as exc:
            await self.close()
            raise BackendError(f"--connect {self.url}: MAVSDK could not open it: {exc}") from exc
        system = await self._mavsdk.first_autopilot(timeout_s=self.discovery_timeout_s)
        if system is None:
            await self.close()
            raise BackendError(f"no autopilot found at {self.url} within {self.discovery_timeout_s:.0f} s")
        self._system = system
        self._offboard = OffboardAsync(system)
        self._action = ActionAsync(system)
        self._param = ParamAsync(system)
        self._direct = MavlinkDirectAsync(system)

    async def close(self) -> None:
        if self._params_task is not None and not self._params_task.done():
            self._params_task.cancel()
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            try:
                await m.__aexit__(None, None, None)
            except Exception as exc:  # pragma: no cover - shutdown noise
                log.debug("mavsdk shutdown: %s", exc)

    # --- receive -----------------------------------------------------------------------------

    async def run(self) -> None:
        if self._direct is None:
            raise BackendError("mavsdk backend not open")
        async for raw in self._direct.subscribe_message(""):
            t_rx = time.monotonic()
            try:
                fields = json.loads(raw.fields_json)
            except ValueError:
                continue
            fields = {k: _fix(v) for k, v in fields.items() if k not in ("message_id", "message_name")}
            msg = _DirectMessage(raw.message_name, raw.system_id, raw.component_id, fields)
            if self.tlog is not None:
                self._log_rx(msg, fields)
            self._dispatch(msg, t_rx)
            self.on_batch_end()  # MAVSDK hands over one message at a time

    def _log_rx(self, msg: _DirectMessage, fields: dict[str, Any]) -> None:
        cls = getattr(mavlink, f"MAVLink_{msg.get_type().lower()}_message", None)
        if cls is None:
            return
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        enc = self._encoders.get(key)
        if enc is None:
            enc = self._encoders[key] = mavlink.MAVLink(None, srcSystem=key[0], srcComponent=key[1])
        try:
            args = []
            for name in cls.fieldnames:
                v = fields.get(name, 0)
                if isinstance(v, str):
                    v = v.encode("utf-8")
                args.append(v)
            self.tlog.write(cls(*args).pack(enc))  # type: ignore[union-attr]
        except Exception:
            self.tlog_reencode_failures += 1

    # --- send --------------------------------------------------------------------------------

    async def send_heartbeat(self) -> None:
        return None  # MAVSDK sends its own GCS heartbeat

    async def send_attitude_target(self, sp: AttitudeTargetNedFrd, time_boot_ms: int) -> None:
        from mavsdk.asyncio.plugins.offboard import Attitude

        roll, pitch, yaw = Quaternion(*sp.quat_ned_frd_wxyz).to_euler_zyx()
        att = Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(sp.thrust_norm))
        if self.tlog is not None:
            q = sp.quat_ned_frd_wxyz
            m = self._tx.set_attitude_target_encode(
                time_boot_ms & 0xFFFFFFFF,
                self.vehicle_sysid,
                self.vehicle_compid,
                7,
                list(q),
                0,
                0,
                0,
                sp.thrust_norm,
            )
            self.tlog.write(m.pack(self._tx))
        self.sent_setpoints += 1
        await self._offboard.set_attitude(att)

    async def _call(self, coro: Any, timeout_s: float) -> int:
        try:
            async with asyncio.timeout(timeout_s):
                await coro
            return MAV_RESULT_ACCEPTED
        except TimeoutError:
            return RESULT_TIMEOUT
        except Exception as exc:
            log.info("mavsdk command failed: %s", exc)
            return _map_error(exc)

    async def arm(self, arm: bool, timeout_s: float = 1.0) -> int:
        coro = self._action.arm() if arm else self._action.disarm()
        return await self._call(coro, max(timeout_s, 2.5))  # MAVSDK retries internally for 2 s

    async def set_mode(self, main_mode: int, sub_mode: int = 0, timeout_s: float = 1.0) -> int:
        if main_mode == PX4_MAIN_OFFBOARD:
            coro = self._offboard.start()
        elif main_mode == PX4_MAIN_AUTO and sub_mode == PX4_SUB_AUTO_LOITER:
            coro = self._action.hold()
        elif main_mode == PX4_MAIN_AUTO and sub_mode == PX4_SUB_AUTO_LAND:
            coro = self._action.land()
        else:
            return MAV_RESULT_UNSUPPORTED
        return await self._call(coro, max(timeout_s, 2.5))

    async def request_telemetry(self, rate_hz: float, load_compid: int | None = None) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        targets = [(self.vehicle_compid, i) for i in (31, 32, 331)]  # ATTITUDE_QUATERNION, LPOS, ODOMETRY
        if load_compid is not None:
            targets.append((load_compid, 331))
        for compid, msg_id in targets:
            fields = {
                "target_system": self.vehicle_sysid,
                "target_component": compid,
                "command": 511,
                "confirmation": 0,
                "param1": float(msg_id),
                "param2": 1e6 / rate_hz,
                "param3": 0.0,
                "param4": 0.0,
                "param5": 0.0,
                "param6": 0.0,
                "param7": 0.0,
            }
            msg = MavlinkMessage(
                message_name="COMMAND_LONG",
                system_id=0,
                component_id=0,
                target_system_id=self.vehicle_sysid,
                target_component_id=compid,
                fields_json=json.dumps(fields),
            )
            try:
                async with asyncio.timeout(1.0):
                    await self._direct.send_message(msg)
            except Exception as exc:
                log.info("mavsdk: SET_MESSAGE_INTERVAL %d to %d failed: %s", msg_id, compid, exc)

    async def read_param(self, name: str, timeout_s: float = 1.0) -> float | None:
        """One parameter from the autopilot's whole list, fetched once (PARAM_REQUEST_LIST)
        within one overall budget, `param_budget_s` from the first read: MAVSDK queues single
        reads, and one missing name (SIM_LOCKSTEP on a real PX4: 6 s of MAVSDK's retries)
        starved every read behind it. A name absent from a complete list is None at once.
        Without a list (the autopilot did not send it in the budget) single reads follow, each
        capped at `timeout_s`."""
        if self._params is None:
            if self._params_task is None:
                self._params_task = asyncio.ensure_future(self._fetch_all_params())
                self._params_deadline = asyncio.get_running_loop().time() + self.param_budget_s
            remaining = self._params_deadline - asyncio.get_running_loop().time()
            if remaining > 0 and not self._params_task.done():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(asyncio.shield(self._params_task), remaining)
            if self._params_task.done() and not self._params_task.cancelled():
                self._params = self._params_task.result()
        if self._params is not None:
            return self._params.get(name)
        return await self._read_one_param(name, timeout_s)

    async def _fetch_all_params(self) -> dict[str, float] | None:
        try:
            allp = await self._param.get_all_params()
        except Exception as exc:
            log.info("mavsdk: the parameter list could not be read: %s", exc)
            return None
        out = {p.name: float(p.value) for p in (*allp.int_params, *allp.float_params)}
        return out or None  # an empty list is no list

    async def _read_one_param(self, name: str, timeout_s: float) -> float | None:
        for getter in (self._param.get_param_float, self._param.get_param_int):
            try:
                async with asyncio.timeout(timeout_s):
                    return float(await getter(name))
            except TimeoutError:
                return None
            except Exception as exc:
                if "WRONG_TYPE" in str(getattr(exc, "_result", exc)) or "WRONG_TYPE" in repr(exc):
                    continue
                return None
        return None
        return None
