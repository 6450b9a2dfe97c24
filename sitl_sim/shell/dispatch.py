"""One handled message → the part that answers it: offboard setpoints (to the vehicle control),
COMMAND_LONG/INT (to `sitl_sim.commands`), the PARAM protocol, TIMESYNC and PING; a GCS
HEARTBEAT turns STATUSTEXT on. Only messages addressed to us (or broadcast) are answered, and
our own echoed back are ignored. A message that fails in its handler is counted, never fatal."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sitl_sim.commands import CommandHandler
from sitl_sim.px4.commander import Commander
from sitl_sim.shell.param_protocol import ParamProtocol
from sitl_sim.shell.shared import SimTime, WireCounters
from sitl_sim.shell.statustext import StatusTexts
from sitl_sim.shell.vehicle_control import VehicleControl
from sitl_sim.wire.messages import HEARTBEAT, MAV_TYPE_GCS, PING, TIMESYNC
from sitl_sim.wire.setpoints import Rejection, decode_attitude_target, decode_position_target

log = logging.getLogger("sitl_sim.server")


@dataclass(eq=False)
class Dispatcher:
    """Routes each message; ``release_stamp()`` is the time_boot_ms a setpoint must carry to
    release the current lockstep period (None outside a lockstep wait)."""

    time: SimTime
    sysid: int
    compid: int
    load_compid: int
    mav: Any  # the autopilot component's sender (TIMESYNC, PING answers)
    counters: WireCounters
    commander: Commander
    params: Mapping[str, float]
    vehicle: VehicleControl
    commands: CommandHandler
    param_protocol: ParamProtocol
    texts: StatusTexts
    release_stamp: Callable[[], int | None]

    def handle(self, m: Any) -> bool:
        """Handle one message; True if it releases the current lockstep period."""
        self.counters.rx_messages += 1
        try:
            return self._dispatch(m)
        except Exception:  # a bad message must never stop the simulator
            log.exception("sitl-sim: error handling %s", m.get_type())
            self.counters.rx_bad += 1
            return False

    def _targets_us(self, m: Any, allow_load: bool = False) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts not in (0, self.sysid):
            return False
        comps = (0, self.compid, self.load_compid) if allow_load else (0, self.compid)
        return tc in comps

    def _dispatch(self, m: Any) -> bool:
        if m.get_srcSystem() == self.sysid and m.get_srcComponent() in (self.compid, self.load_compid):
            return False  # our own messages echoed back
        mid = m.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            return self._on_set_attitude_target(m)
        if mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            return self._on_set_position_target(m)
        if mid == HEARTBEAT:
            if m.type == MAV_TYPE_GCS:
                self.texts.gcs_seen = True
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            if self._targets_us(m, allow_load=True):
                self.commands.handle(
                    m, m.command, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
                )
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            if self._targets_us(m, allow_load=True):
                self.commands.handle(
                    m, m.command, [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z]
                )
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._targets_us(m):
                self.param_protocol.on_request_list()
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._targets_us(m):
                self.param_protocol.on_read(m)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            if self._targets_us(m):
                self.param_protocol.on_set(m)
        elif mid == TIMESYNC:
            if m.tc1 == 0:
                self.mav.send(self.mav.timesync_encode(int(self.time.t_s * 1e9), m.ts1))
        elif mid == PING and m.target_system == 0 and m.target_component == 0:
            self.mav.send(self.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()))
        return False

    # -- setpoints ------------------------------------------------------------------------
    def _releases(self, m: Any) -> bool:
        stamp = self.release_stamp()
        return stamp is not None and m.time_boot_ms == stamp

    def _on_set_attitude_target(self, m: Any) -> bool:
        if not self._targets_us(m):
            return False
        release = self._releases(m)
        vc = self.vehicle
        sp, warnings = decode_attitude_target(m, self.params["SIM_ATT_RATE_FF"] >= 1, vc.held_thrust_norm())
        for w in warnings:
            self.texts.warn_refused(w.key, w.text)
        if sp is not None:
            vc.take_setpoint(sp)
            self._taken()
        return release

    def _on_set_position_target(self, m: Any) -> bool:
        if not self._targets_us(m):
            return False
        release = self._releases(m)
        sp = decode_position_target(m)
        if isinstance(sp, Rejection):
            self.texts.warn_refused(sp.key, sp.text)
            return release
        self.vehicle.take_setpoint(sp)
        self._taken()
        return release

    def _taken(self) -> None:
        self.counters.setpoints_received += 1
        self.commander.on_setpoint(self.time.t_s)
