"""One PX4 SITL on our physics inside a Python process: for the px4 tests and the fidelity script.

`HilSession` starts the bridge in a thread and PX4 as a child process (stopped by pid on exit);
`OffboardProbe` is a small pymavlink client on PX4's offboard port (what a companion would be):
bounded waits for messages, arming, mode changes and setpoint streaming. Truth is read from the
bridge (`session.truth()`), PX4's view from its own messages.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from sitl_sim.hil.bridge import HilBridge, HilConfig, gps_px4_params, mocap_px4_params
from sitl_sim.hil.px4_process import Px4Process
from sitl_sim.hil.sensors import NoiseConfig
from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_px4_params, load_vehicle
from sitl_sim.plant.physics import PlantState
from sitl_sim.plant.scenario import Scenario, default_scenario

__all__ = ["PX4_MODE_OFFBOARD", "HilSession", "OffboardProbe", "px4_custom_mode"]

# PX4 custom_mode: main mode in bits 16..23, sub mode in bits 24..31
PX4_MODE_OFFBOARD = 6 << 16


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def _param_value(m: Any) -> float:
    """PARAM_VALUE's value: PX4 sends integer parameters bytewise in the float field."""
    if m.param_type in (mavutil.mavlink.MAV_PARAM_TYPE_INT32, mavutil.mavlink.MAV_PARAM_TYPE_UINT32,
                        mavutil.mavlink.MAV_PARAM_TYPE_INT16, mavutil.mavlink.MAV_PARAM_TYPE_INT8,
                        mavutil.mavlink.MAV_PARAM_TYPE_UINT8, mavutil.mavlink.MAV_PARAM_TYPE_UINT16):
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)


class HilSession:
    """PX4 + bridge; use as a context manager. `on_step` runs in the bridge thread every 4 ms."""

    def __init__(self, px4_dir: str | Path, instance: int, *, mocap: bool = True, speed: float = 1.0,
                 seed: int = 0, vehicle_path: str | Path = DEFAULT_VEHICLE_PATH,
                 scenario: Scenario | None = None, extra_params: dict[str, float] | None = None,
                 noise: NoiseConfig | None = None, on_step: Callable[[HilBridge], None] | None = None,
                 workdir: str | Path | None = None) -> None:
        self.vehicle = load_vehicle(vehicle_path)
        self.scenario = scenario or default_scenario(self.vehicle.cable_length_m)
        self.config = HilConfig(instance=instance, speed=speed, mocap=mocap, seed=seed,
                                noise=noise or NoiseConfig())
        nz = self.config.noise
        params = (mocap_px4_params(nz) if mocap
                  else gps_px4_params(nz, self.scenario.home_lat_deg, self.scenario.home_lon_deg))
        params.update(load_px4_params(vehicle_path))
        params.update(extra_params or {})
        self.params = params
        self._stop = threading.Event()
        self.bridge = HilBridge(self.config, self.vehicle, self.scenario, stop_requested=self._stop.is_set,
                                on_step=on_step)
        self.px4 = Px4Process(px4_dir, instance, params, workdir)
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> HilSession:
        self.bridge.listen()
        try:
            self.px4.start()
        except BaseException:
            self.bridge.close()
            raise
        self._thread = threading.Thread(target=self._run, name=f"hil-{self.config.instance}", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self.bridge.accept(alive=self.px4.alive)
            self.bridge.run()
        except BaseException as exc:  # handed to the test thread through self.error
            self.error = exc

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=15.0)
        self.px4.stop()
        self.bridge.close()
        if exc[0] is None:
            self.px4.remove_workdir()

    def truth(self) -> PlantState:
        return self.bridge.state

    def check(self) -> None:
        if self.error is not None:
            raise RuntimeError(f"HIL bridge failed: {self.error}\n--- px4.log tail ---\n"
                               + self.px4.log_text()[-3000:])


class OffboardProbe:
    """A pymavlink client on PX4's offboard port (UDP 14540+N, PX4 sends there)."""

    def __init__(self, instance: int, session: HilSession | None = None) -> None:
        self.instance = instance
        self.session = session
        self.conn: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + instance}", source_system=245,
                                                   source_component=191, dialect="common")
        self.target_system = instance + 1
        self.last: dict[str, Any] = {}
        self.heartbeat: Any = None

    def close(self) -> None:
        self.conn.close()

    def _pump(self, timeout_s: float) -> Any:
        if self.session is not None:
            self.session.check()
        m = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if m is not None:
            self.last[m.get_type()] = m
            if (m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                    and m.get_srcSystem() == self.target_system):
                self.heartbeat = m
        return m

    def wait(self, pred: Callable[[], bool], timeout_s: float, what: str,
             each: Callable[[], None] | None = None) -> None:
        """Pump messages until pred() (bounded); `each` runs every ~50 ms (setpoint streaming)."""
        deadline = time.monotonic() + timeout_s
        next_each = 0.0
        while not pred():
            now = time.monotonic()
            if now > deadline:
                raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
            if each is not None and now >= next_each:
                each()
                next_each = now + 0.05
            self._pump(0.02)

    def hold(self, seconds: float, each: Callable[[], None] | None = None) -> None:
        """Pump messages (and stream with `each`) for `seconds` of wall time."""
        t_end = time.monotonic() + seconds
        self.wait(lambda: time.monotonic() > t_end, seconds + 5.0, "holding", each)

    def arm_in_offboard(self, each: Callable[[], None], timeout_s: float = 60.0) -> None:
        """Ask for OFFBOARD and arming, streaming `each`, until the heartbeat shows both (bounded:
        PX4 refuses OFFBOARD until it has had setpoints for a while)."""
        deadline = time.monotonic() + timeout_s
        while not (self.armed and self.custom_mode == PX4_MODE_OFFBOARD):
            if time.monotonic() > deadline:
                raise TimeoutError("PX4 did not arm in OFFBOARD")
            self.set_mode(PX4_MODE_OFFBOARD)
            self.arm()
            self.hold(1.0, each)

    def wait_msg(self, name: str, timeout_s: float) -> Any:
        self.last.pop(name, None)
        self.wait(lambda: name in self.last, timeout_s, name)
        return self.last[name]

    def set_interval(self, msg_id: int, hz: float) -> None:
        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def param(self, name: str, timeout_s: float = 10.0) -> float:
        got: dict[str, float] = {}

        def ask() -> None:
            self.conn.mav.param_request_read_send(self.target_system, 1, name.encode(), -1)

        def seen() -> bool:
            m = self.last.pop("PARAM_VALUE", None)
            if m is not None and m.param_id == name:
                got["v"] = _param_value(m)
            return "v" in got

        deadline = time.monotonic() + timeout_s
        while not seen():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no PARAM_VALUE for {name} within {timeout_s:g} s")
            ask()
            t_end = time.monotonic() + 0.5
            while time.monotonic() < t_end and not seen():
                self._pump(0.05)
        return got["v"]

    def command(self, cmd: int, *p: float) -> None:
        args = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(self.target_system, 1, cmd, 0, *args)

    def arm(self, arm: bool = True) -> None:
        self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def set_mode(self, custom_mode: int) -> None:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(main), float(sub))

    @property
    def custom_mode(self) -> int | None:
        return None if self.heartbeat is None else int(self.heartbeat.custom_mode)

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & 128)

    def send_position_ned(self, x: float, y: float, z: float, yaw_rad: float = 0.0) -> None:
        mask = 0b0000_1001_1111_1000  # position + yaw only
        self.conn.mav.set_position_target_local_ned_send(0, self.target_system, 1,
                                                         mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                         x, y, z, 0, 0, 0, 0, 0, 0, yaw_rad, 0)

    def send_attitude(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float) -> None:
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
             cr * cp * sy - sr * sp * cy]
        self.conn.mav.set_attitude_target_send(0, self.target_system, 1, 0b0000_0111, q, 0, 0, 0, thrust)

    def send_rates_frd(self, p: float, q: float, r: float, thrust: float) -> None:
        self.conn.mav.set_attitude_target_send(0, self.target_system, 1, 0b1000_0000, [1, 0, 0, 0],
                                               p, q, r, thrust)
