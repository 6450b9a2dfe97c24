"""The simulator side of PX4's simulator_mavlink link: our plant as the physics of a real PX4.

`HilBridge.run()` listens on TCP 127.0.0.1:4560+N (PX4 is the client), then runs lockstep: each
4 ms physics step it sends HIL_SENSOR (plus HIL_GPS at the GPS rate and, in mocap mode, the UAV's
pose at the mocap rate) and advances only when PX4 answers with HIL_ACTUATOR_CONTROLS.
While PX4 boots it sends none; until the first one arrives the bridge steps with motors off at
the wall-clock pace.

The UAV's mocap pose goes to PX4 on the simulator link itself: ODOMETRY (estimator type
VISION, which PX4 routes to EKF2's external vision), written right after the HIL_SENSOR of the
same step. PX4's simulator_mavlink stamps an ODOMETRY with its own clock when it handles it
(`timestamp_sample = hrt_absolute_time()`, the message's time_usec unused) and handles the
simulator link in order, so the pose is stamped with exactly that HIL_SENSOR's time and is the
truth of the same instant as the IMU sample (minus `mocap_latency_s`, which EKF2_EV_DELAY is
set to), whatever the scheduling; Gazebo sends its vision pose on this link too. (Until 18 Dec
it went over the UDP offboard link, where PX4's MAVLink receiver, another thread, takes it; the
change made no measurable difference to the flights, docs/px4_tracking.md.)

IMU 0's accel and gyro are sent so that PX4's conversion to int16 FIFO counts, which truncates,
gives the rounded count (`sensors.px4_fifo_value`): truncated, every reading lost up to one count
towards zero (1.07 mrad/s, 4.8 mm/s^2), and EKF2 made of it a tilt error of ~1 mrad and a
velocity error of up to 9 mm/s in paper_sim1's Track, 2-3 cm of load error against the motion
(docs/px4_tracking.md).

The offboard link (PX4's UDP 14580+N ⇄ the companion's 14540+N) runs through one UDP socket of
ours: PX4 answers the first address it hears from (its "partner IP") and a `udpin` companion the
last one, so a third sender on that link must be a proxy. Through it go the EKF origin to PX4
(mocap mode) and the load's ODOMETRY to the companion (the vehicle's sysid, compid 197, as the
bundled stand-in sends it).

Why 4 ms: PX4 SITL integrates the IMU at IMU_INTEG_RATE = 250 Hz (set by rcS), jMAVSim and
Gazebo send HIL_SENSOR at 250 Hz, and PX4's rate controller runs once per gyro sample; the
plant substeps it at its own 1 ms inside.

Blocking sockets with select timeouts: every wait is bounded (`stall_timeout_s` once PX4 is in
lockstep, `connect_timeout_s` for the connection). Frames: our ENU/FLU inside, NED/FRD on the wire.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.frames import enu_to_ned
from sitl_sim.hil.actuators import rotor_commands
from sitl_sim.hil.sensors import (
    PX4_FIFO_ACCEL_LSB_M_S2,
    PX4_FIFO_GYRO_LSB_RAD_S,
    NoiseConfig,
    SensorSuite,
    dipole_declination_deg,
    px4_fifo_value,
)
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.physics import Plant, PlantState
from sitl_sim.plant.scenario import Scenario

__all__ = ["HilBridge", "HilConfig", "HilError", "gps_px4_params", "mocap_px4_params"]

log = logging.getLogger(__name__)

STEP_S = 0.004
# mocap mode: the EKF origin (home) goes to PX4 every second for the first 20 s of sim time
ORIGIN_EVERY_STEPS = 250
ORIGIN_UNTIL_S = 20.0
SIM_PORT_BASE = 4560
OFFBOARD_PORT_BASE = 14540  # the companion listens here (PX4 sends to it)
PX4_OFFBOARD_RX_BASE = 14580  # PX4's own socket of that link
NAN = float("nan")


class HilError(RuntimeError):
    """The HIL link failed (PX4 never connected, stopped answering, or the port is taken)."""


@dataclass(frozen=True)
class HilConfig:
    instance: int = 0
    speed: float = 1.0
    mocap: bool = True  # False: GPS-only mode
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    seed: int = 0
    physics_dt_s: float = 0.001
    load_compid: int = 197
    load_rate_hz: float = 50.0
    load_noise_m: float = 0.0
    load_latency_s: float = 0.0
    connect_timeout_s: float = 60.0
    stall_timeout_s: float = 10.0
    duration_s: float | None = None  # stop after this much sim time
    # ports (tests): None = PX4's for the instance; sim_port 0 = any free port (`HilBridge.sim_port`
    # after `listen`); offboard_ports = (PX4's own offboard UDP port, the companion's)
    sim_port: int | None = None
    offboard_ports: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.instance <= 9:  # PX4's rcS sends every instance above 9 to remote port 14549
            raise ValueError(f"--instance: must be 0..9, got {self.instance}")
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"--speed: must be a positive number, got {self.speed}")
        if not (0 < self.physics_dt_s <= STEP_S):
            raise ValueError(f"physics_dt_s must be in (0, {STEP_S}], got {self.physics_dt_s}")


def mocap_px4_params(noise: NoiseConfig) -> dict[str, float]:
    """EKF2 set-up for external vision as the only position, height and yaw source."""
    return {
        "EKF2_EV_CTRL": 15.0,  # horizontal + vertical position, velocity, yaw
        "EKF2_HGT_REF": 3.0,  # vision
        "EKF2_GPS_CTRL": 0.0,
        "EKF2_MAG_TYPE": 5.0,  # no magnetometer fusion: yaw from vision
        "EKF2_BARO_CTRL": 0.0,
        "EKF2_EV_DELAY": round(noise.mocap_latency_s * 1000.0, 1),
        "EKF2_EVP_NOISE": max(0.01, noise.mocap_pos_m),
        "EKF2_EVA_NOISE": 0.05,
        "EKF2_EV_NOISE_MD": 1.0,  # use the parameters, not the message's covariance
        "COM_ARM_WO_GPS": 1.0,
    }


def gps_px4_params(noise: NoiseConfig, home_lat_deg: float, home_lon_deg: float) -> dict[str, float]:
    """EKF2 set-up for GPS + magnetometer + baro: the delay of the simulated GPS, and the simulated
    field's declination instead of the World Magnetic Model's (sitl_sim.hil.sensors says why)."""
    return {"EKF2_GPS_DELAY": round(noise.gps_delay_s * 1000.0, 1), "EKF2_EV_CTRL": 0.0,
            "EKF2_DECL_TYPE": 0.0,
            "EKF2_MAG_DECL": round(dipole_declination_deg(home_lat_deg, home_lon_deg), 2)}


class _Sink:
    """File-like object pymavlink writes encoded frames into."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def write(self, data: bytes) -> None:
        self.buf += data


class HilBridge:
    """Our plant behind PX4's simulator port. `run()` blocks until the duration, a stop request
    (`stop_requested` returning True), PX4 closing the link, or a bounded wait expiring."""

    def __init__(self, config: HilConfig, vehicle: VehicleParams, scenario: Scenario,
                 stop_requested: Callable[[], bool] = lambda: False,
                 on_step: Callable[[HilBridge], None] | None = None) -> None:
        self.config = config
        self.vehicle = vehicle
        self.scenario = scenario
        self.stop_requested = stop_requested
        self.on_step = on_step
        rng = np.random.default_rng(config.seed)
        self.plant = Plant(vehicle, dt_s=config.physics_dt_s, rng=np.random.default_rng(config.seed + 1))
        self.plant.set_state(uav_pos_enu_m=scenario.uav_pos_enu_m, load_pos_enu_m=scenario.load_pos_enu_m,
                             uav_quat_wxyz=scenario.uav_quat_wxyz)
        self.sensors = SensorSuite(scenario.home_lat_deg, scenario.home_lon_deg, scenario.home_alt_m,
                                   vehicle.g_m_s2, config.noise, rng)
        self._load_rng = np.random.default_rng(config.seed + 2)
        self.state: PlantState = self.plant.state
        self.steps = 0
        self.actuator_msgs = 0
        self.lockstep_from_step: int | None = None  # the step at which PX4 first answered
        self.armed = False
        self.rotor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.px4_sysid = config.instance + 1
        self._tx = _Sink()
        self._mav = mavlink.MAVLink(self._tx, srcSystem=self.px4_sysid, srcComponent=51)
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self._load_tx = _Sink()
        self._load_mav = mavlink.MAVLink(self._load_tx, srcSystem=self.px4_sysid,
                                         srcComponent=config.load_compid)
        self._load_hist: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = []
        self.load_rate_hz = config.load_rate_hz  # SET_MESSAGE_INTERVAL to the load's compid sets it
        self._companion_rx = mavlink.MAVLink(None)  # reads the companion's datagrams for that only
        self._companion_rx.robust_parsing = True
        self._conn: socket.socket | None = None
        self._server: socket.socket | None = None
        self._udp: socket.socket | None = None
        self.sim_port = SIM_PORT_BASE + config.instance if config.sim_port is None else config.sim_port
        px4_port, companion_port = config.offboard_ports or (PX4_OFFBOARD_RX_BASE + config.instance,
                                                              OFFBOARD_PORT_BASE + config.instance)
        self._px4_addr = ("127.0.0.1", px4_port)
        self._companion_addr = ("127.0.0.1", companion_port)

    # ------------------------------------------------------------------ sockets
    def listen(self) -> None:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            srv.bind(("127.0.0.1", self.sim_port))
        except OSError as exc:
            srv.close()
            raise HilError(f"cannot listen on TCP 127.0.0.1:{self.sim_port}: {exc.strerror or exc}") from None
        srv.listen(1)
        self.sim_port = srv.getsockname()[1]
        self._server = srv
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        udp.setblocking(False)
        self._udp = udp

    def accept(self, alive: Callable[[], bool] = lambda: True) -> None:
        """Wait (bounded by connect_timeout_s) for PX4 to connect; `alive` False aborts early."""
        assert self._server is not None
        deadline = time.monotonic() + self.config.connect_timeout_s
        while True:
            if self.stop_requested():
                raise HilError("stopped before PX4 connected")
            if not alive():
                raise HilError("PX4 exited before it connected (see its px4.log)")
            left = deadline - time.monotonic()
            if left <= 0:
                raise HilError(f"PX4 did not connect to TCP 127.0.0.1:{self.sim_port} within "
                               f"{self.config.connect_timeout_s:g} s")
            r, _, _ = select.select([self._server], [], [], min(0.2, left))
            if r:
                conn, _ = self._server.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.setblocking(False)
                self._conn = conn
                log.info("PX4 connected on TCP %d", self.sim_port)
                return

    def close(self) -> None:
        for s in (self._conn, self._server, self._udp):
            if s is not None:
                s.close()
        self._conn = self._server = self._udp = None

    def _send_tcp(self) -> None:
        conn = self._conn
        assert conn is not None
        data = bytes(self._tx.buf)
        self._tx.buf.clear()
        view = memoryview(data)
        deadline = time.monotonic() + self.config.stall_timeout_s
        while view:
            _, w, _ = select.select([], [conn], [], 0.1)
            if w:
                try:
                    n = conn.send(view)
                except (BrokenPipeError, ConnectionResetError):
                    raise HilError("PX4 closed the simulator link") from None
                view = view[n:]
            elif time.monotonic() > deadline:
                raise HilError("PX4 stopped reading the simulator link")

    def _recv_actuators(self, timeout_s: float) -> bool:
        """Read what PX4 sent; True once a HIL_ACTUATOR_CONTROLS arrived (bounded by timeout_s)."""
        conn = self._conn
        assert conn is not None
        deadline = time.monotonic() + timeout_s
        got = False
        while True:
            left = max(0.0, deadline - time.monotonic())
            r, _, _ = select.select([conn], [], [], 0.0 if got else left)
            if not r:
                return got
            try:
                data = conn.recv(65536)
            except BlockingIOError:
                continue
            except ConnectionResetError:
                data = b""
            if not data:
                raise HilError("PX4 closed the simulator link")
            for m in self._rx.parse_buffer(data) or []:
                if m.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                    self.rotor_cmd = rotor_commands(m.controls, m.mode)
                    self.armed = bool(m.mode & 128)
                    self.actuator_msgs += 1
                    if self.lockstep_from_step is None:
                        self.lockstep_from_step = self.steps
                    got = True

    # ------------------------------------------------------------------ messages
    def _time_us(self) -> int:
        return 4000 + round(self.state.t_s * 1e6)  # strictly increasing from the first step

    def _send_sensors(self) -> None:
        s = self.state
        imu = self.sensors.imu(s)
        m = imu.mag_frd_gauss
        # IMU 0 becomes int16 FIFO counts in PX4 by truncation: send what rounds instead
        a = [px4_fifo_value(v, PX4_FIFO_ACCEL_LSB_M_S2) for v in imu.accel_frd_m_s2]
        g = [px4_fifo_value(v, PX4_FIFO_GYRO_LSB_RAD_S) for v in imu.gyro_frd_rad_s]
        t_us = self._time_us()
        self._mav.hil_sensor_send(t_us, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                                  imu.abs_pressure_hpa, 0.0, imu.pressure_alt_m, imu.temperature_c,
                                  imu.fields_updated, 0)
        nz = self.config.noise
        k = self.steps
        if k % max(1, round(1.0 / (nz.gps_rate_hz * STEP_S))) == 0:
            fix = self.sensors.gps(s.t_s)
            self._mav.hil_gps_send(t_us, 3, fix.lat_e7, fix.lon_e7, fix.alt_mm, fix.eph_cm, fix.epv_cm,
                                   fix.vel_cm_s, fix.vn_cm_s, fix.ve_cm_s, fix.vd_cm_s, fix.cog_cdeg,
                                   fix.satellites)
        if self.config.mocap and k % max(1, round(1.0 / (nz.mocap_rate_hz * STEP_S))) == 0:
            self._mocap_odometry(t_us)
        self._send_tcp()

    def _mocap_odometry(self, t_us: int) -> None:
        """The UAV's mocap pose into the simulator-link buffer, behind this step's HIL_SENSOR
        (module docstring: PX4 stamps it with that HIL_SENSOR's time)."""
        mc = self.sensors.mocap(self.state.t_s)
        cov = [NAN] + [0.0] * 20
        # time_usec: when the pose was true on PX4's clock (PX4 ignores it on this link)
        t_meas_us = t_us - round((self.state.t_s - mc.t_meas_s) * 1e6)
        self._mav.odometry_send(t_meas_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                *mc.pos_ned_m, mc.quat_ned_frd, NAN, NAN, NAN, NAN, NAN, NAN, cov, cov, 0,
                                mavlink.MAV_ESTIMATOR_TYPE_VISION, 100)

    def _offboard_link_step(self) -> None:
        """The offboard link through our UDP proxy: relay PX4 ⇄ companion, inject the UAV's mocap
        ODOMETRY towards PX4 and the load's ODOMETRY towards the companion, each at its rate."""
        udp = self._udp
        if udp is None:
            return
        cfg = self.config
        px4_addr, companion_addr = self._px4_addr, self._companion_addr
        for _ in range(256):  # bounded per step; the rest waits 4 ms
            try:
                data, addr = udp.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                break
            if addr[1] == px4_addr[1]:
                self._sendto(data, companion_addr)
            elif not self._answer_load_rate_request(data, companion_addr):
                self._sendto(data, px4_addr)
        s = self.state
        if cfg.mocap and self.steps % ORIGIN_EVERY_STEPS == 0 and s.t_s < ORIGIN_UNTIL_S:
            # mocap only: without an EKF origin PX4 has no global position, and then refuses
            # Hold (AUTO_LOITER needs one) -- the companion's Hold was ACKed and never taken.
            # A lab sets the origin (QGroundControl does); here: home, once a second at first
            sc = self.scenario
            self._mav.set_gps_global_origin_send(self.px4_sysid, round(sc.home_lat_deg * 1e7),
                                                 round(sc.home_lon_deg * 1e7), round(sc.home_alt_m * 1000),
                                                 self._time_us())
            self._sendto(bytes(self._tx.buf), px4_addr)
            self._tx.buf.clear()
        self._load_hist.append((s.t_s, s.load_pos_enu_m, s.load_vel_enu_m_s))
        while len(self._load_hist) > 2 and self._load_hist[1][0] < s.t_s - cfg.load_latency_s - 0.05:
            self._load_hist.pop(0)
        if self.load_rate_hz <= 0 or self.steps % max(1, round(1.0 / (self.load_rate_hz * STEP_S))) != 0:
            return
        t_meas, pos, vel = self._load_hist[0]
        for item in self._load_hist:
            if item[0] <= s.t_s - cfg.load_latency_s + 1e-9:
                t_meas, pos, vel = item
        if cfg.load_noise_m > 0:
            n = self._load_rng.normal(0.0, cfg.load_noise_m, 3)
            pos = (pos[0] + float(n[0]), pos[1] + float(n[1]), pos[2] + float(n[2]))
        p, v = enu_to_ned(pos), enu_to_ned(vel)
        cov = [NAN] + [0.0] * 20
        self._load_mav.odometry_send(4000 + round(t_meas * 1e6), mavlink.MAV_FRAME_LOCAL_NED,
                                     mavlink.MAV_FRAME_LOCAL_NED, p[0], p[1], p[2], (1.0, 0.0, 0.0, 0.0),
                                     v[0], v[1], v[2], 0.0, 0.0, 0.0, cov, cov, 0,
                                     mavlink.MAV_ESTIMATOR_TYPE_MOCAP, 100)
        self._sendto(bytes(self._load_tx.buf), companion_addr)
        self._load_tx.buf.clear()

    def _answer_load_rate_request(self, data: bytes, companion_addr: tuple[str, int]) -> bool:
        """The load's ODOMETRY is ours, not PX4's: a SET_MESSAGE_INTERVAL for it (to the load's
        compid, as the companion asks and checks) sets its rate (bounded to one per physics step)
        and is ACKed from that compid, as the bundled stand-in does. True when it was that
        request (not relayed: PX4 ignores commands to another component)."""
        if b"\xfd" not in data[:1] and b"\xfe" not in data[:1]:
            return False
        self._companion_rx.buf = bytearray()  # parser state never crosses a datagram
        self._companion_rx.buf_index = 0
        try:
            msgs = self._companion_rx.parse_buffer(data) or []
        except Exception:  # a bad datagram is relayed untouched; PX4 judges it
            return False
        if len(msgs) != 1:
            return False
        m = msgs[0]
        if not (m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                and m.target_system == self.px4_sysid and m.target_component == self.config.load_compid
                and int(m.param1) == mavlink.MAVLINK_MSG_ID_ODOMETRY):
            return False
        interval_us = m.param2
        ok = math.isfinite(interval_us) and interval_us > 0
        if ok:
            self.load_rate_hz = min(1.0 / STEP_S, 1e6 / interval_us)
        result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        self._load_mav.command_ack_send(m.command, result)
        self._sendto(bytes(self._load_tx.buf), companion_addr)
        self._load_tx.buf.clear()
        return True

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        assert self._udp is not None
        with contextlib.suppress(OSError):  # nobody listening there yet (ICMP port unreachable)
            self._udp.sendto(data, addr)

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        """Lockstep until duration_s, a stop request or an error (HilError)."""
        cfg = self.config
        n_sub = round(STEP_S / cfg.physics_dt_s)
        wall0 = time.monotonic()
        t0 = self.state.t_s
        while True:
            if self.stop_requested():
                return
            if cfg.duration_s is not None and self.state.t_s >= cfg.duration_s:
                return
            self.sensors.record(self.state)
            self._send_sensors()
            if self.actuator_msgs == 0:
                # PX4 still booting: step with motors off, at the wall-clock pace
                self._recv_actuators(STEP_S / cfg.speed)
            elif not self._recv_actuators(cfg.stall_timeout_s):
                raise HilError(f"PX4 sent no HIL_ACTUATOR_CONTROLS for {cfg.stall_timeout_s:g} s")
            self.plant.step_rotors(self.rotor_cmd, n_sub)
            self.state = self.plant.state
            self.steps += 1
            self._offboard_link_step()
            if self.on_step is not None:
                self.on_step(self)
            ahead = (self.state.t_s - t0) / cfg.speed - (time.monotonic() - wall0)
            if ahead > 0:
                time.sleep(min(ahead, 0.1))
