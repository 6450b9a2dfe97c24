"""MAVLink commands (COMMAND_LONG / COMMAND_INT) as PX4 answers them: arming, mode changes,
message intervals and requests, each acknowledged with a COMMAND_ACK (docs/sitl.md).

`CommandHandler` decides and acknowledges; the vehicle state it reads is the server's
(`CommandHost`, public state) and the telemetry it sends is `sitl_sim.shell.telemetry_schedule`'s
(`CommandHooks`, passed as bound methods). Logging only; never prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from sitl_sim.config import SitlConfig
from sitl_sim.plant.physics import PlantState
from sitl_sim.px4.battery import Battery
from sitl_sim.px4.commander import (
    ACCEPTED,
    DENIED,
    UNSUPPORTED,
    Commander,
    Decision,
    Mode,
    mode_from_px4,
)
from sitl_sim.wire.messages import FORCE_MAGIC, ODOMETRY


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class CommandHost(Protocol):
    """The server's public state a command reads or changes."""

    config: SitlConfig
    commander: Commander
    battery: Battery
    home_enu_m: tuple[float, float, float]

    @property
    def intervals_s(self) -> dict[int, float]: ...

    @property
    def t_s(self) -> float: ...

    @property
    def armed(self) -> bool: ...


@dataclass(frozen=True)
class CommandHooks:
    """What a command makes the server do."""

    state: Callable[[], PlantState]
    apply: Callable[[Decision, Any, int], None]  # texts, HEARTBEAT and ACKs of a decision
    set_interval: Callable[[float, int, bool], bool]  # (interval_us, msg_id, load) -> accepted
    send_one: Callable[[int], bool]  # False: no encoder for that message id
    send_home: Callable[[], None]
    send_load_odometry: Callable[[], None]
    send_autopilot_version: Callable[[], None]


class CommandHandler:
    """Handles commands to the vehicle (``mav``) and to the load component (``mav_load``)."""

    def __init__(self, host: CommandHost, hooks: CommandHooks, mav: Any, mav_load: Any) -> None:
        self.host = host
        self.hooks = hooks
        self.mav = mav
        self.mav_load = mav_load

    def ack(self, m: Any, command: int, result: int, comp: int | None = None) -> None:
        mav = self.mav_load if comp == self.host.config.load_compid else self.mav
        mav.send(mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def handle(self, m: Any, cmd: int, p: list[float]) -> None:
        """One COMMAND_LONG/COMMAND_INT addressed to the vehicle or to the load component."""
        host, hk = self.host, self.hooks
        t = host.t_s
        to_load = m.target_component == host.config.load_compid
        if to_load:
            if (
                cmd in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE)
                and p[0] == ODOMETRY
            ):
                if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    ok = hk.set_interval(p[1], ODOMETRY, True)
                    self.ack(m, cmd, ACCEPTED if ok else DENIED, host.config.load_compid)
                else:
                    hk.send_load_odometry()
                    self.ack(m, cmd, ACCEPTED, host.config.load_compid)
            else:
                self.ack(m, cmd, UNSUPPORTED, host.config.load_compid)
            return
        s = hk.state()
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                self.ack(m, cmd, DENIED)
                return
            force = math.isfinite(p[1]) and int(p[1]) == FORCE_MAGIC
            was_armed = host.armed
            d = host.commander.request_arm(
                t,
                p[0] == 1.0,
                force,
                landed=s.uav_on_ground or s.uav_pos_enu_m[2] < 0.05,
                battery_ok=host.battery.ok,
            )
            hk.apply(d, m, cmd)
            if host.armed and not was_armed:
                # as PX4: home is set where the vehicle arms, and announced (the local origin stays)
                host.home_enu_m = s.uav_pos_enu_m
                hk.send_home()
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]) or not int(p[0]) & 1:
                self.ack(m, cmd, DENIED)
                return
            sub = int(p[2]) if math.isfinite(p[2]) else 0
            hk.apply(host.commander.request_mode(t, mode_from_px4(int(p[1]), sub)), m, cmd)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            hk.apply(host.commander.request_mode(t, Mode.LAND), m, cmd)
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            hk.apply(host.commander.request_mode(t, Mode.TAKEOFF), m, cmd)
        elif cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            hk.apply(host.commander.request_mode(t, Mode.HOLD), m, cmd)
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            hk.apply(host.commander.request_mode(t, Mode.RTL), m, cmd)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = _finite(p[0], p[1]) and hk.set_interval(p[1], int(p[0]), False)
            self.ack(m, cmd, ACCEPTED if ok else DENIED)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid in host.intervals_s:
                iv = host.intervals_s[mid]
                self.mav.send(self.mav.message_interval_encode(mid, int(iv * 1e6) if iv > 0 else -1))
                self.ack(m, cmd, ACCEPTED)
            else:
                self.ack(m, cmd, DENIED)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if hk.send_one(mid):
                self.ack(m, cmd, ACCEPTED)
            else:
                self.ack(m, cmd, DENIED)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.ack(m, cmd, ACCEPTED)
            hk.send_autopilot_version()
        else:
            self.ack(m, cmd, UNSUPPORTED)
