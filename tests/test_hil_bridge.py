"""The HIL bridge against a fake PX4 on the simulator link (no PX4 needed): what PX4 makes of the
IMU readings and where the mocap pose goes (docs/px4_tracking.md).

The fake PX4 connects to the bridge's TCP port (ephemeral), answers every HIL_SENSOR with a
HIL_ACTUATOR_CONTROLS (armed, an uneven thrust so that the vehicle lifts and turns) and records
the stream in order. PX4's own conversion of IMU 0 into FIFO counts is emulated as PX4's
simulator_mavlink does it: float32 value / float32 LSB, truncated toward zero into int16.
"""

from __future__ import annotations

import math
import socket
import threading
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd
from sitl_sim.hil.bridge import HilBridge, HilConfig
from sitl_sim.hil.sensors import (
    PX4_FIFO_ACCEL_LSB_M_S2,
    PX4_FIFO_GYRO_LSB_RAD_S,
    NoiseConfig,
    SensorSuite,
    px4_fifo_value,
)
from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
from sitl_sim.plant.physics import PlantState
from sitl_sim.plant.scenario import default_scenario

QUIET = NoiseConfig(accel_m_s2=0.0, gyro_rad_s=0.0, accel_bias_m_s2=0.0, gyro_bias_rad_s=0.0,
                    mag_gauss=0.0, baro_hpa=0.0, mocap_pos_m=0.0)
PX4_CLOCK_OFFSET_US = 4000  # HIL_SENSOR.time_usec = 4000 us + sim time (sitl_sim.hil.bridge)


def px4_fifo_count(value: float, lsb: float) -> int:
    """What PX4's simulator_mavlink stores for IMU 0: int16(float32 value / float32 lsb), which
    C++ truncates toward zero."""
    return int(np.trunc(np.float32(value) / np.float32(lsb)))


@pytest.mark.parametrize("lsb", [PX4_FIFO_GYRO_LSB_RAD_S, PX4_FIFO_ACCEL_LSB_M_S2])
def test_fifo_value_turns_into_the_rounded_count_under_px4s_truncation(lsb: float) -> None:
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-40 * lsb, 40 * lsb, 4000), (np.arange(-50, 51) + 0.5) * lsb,
                         np.arange(-50, 51) * lsb, [0.0, 0.49 * lsb, -0.49 * lsb, -9.81, 9.81]])
    for x in xs:
        assert px4_fifo_count(px4_fifo_value(float(x), lsb), lsb) == round(float(x) / lsb), x
    # what sending the reading itself gives: counts lost towards zero (the bias this removes)
    truncated = np.array([px4_fifo_count(float(x), lsb) for x in xs[:4000]])
    rounded = np.round(xs[:4000] / lsb)
    assert np.mean(np.abs(truncated) < np.abs(rounded)) > 0.4


class FakePx4:
    """PX4's side of the simulator link: answers each HIL_SENSOR, records what arrives in order."""

    def __init__(self, port: int, controls: tuple[float, float, float, float]) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.controls = controls
        self.stream: list[Any] = []
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="fake-px4", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        rx = mavlink.MAVLink(None)
        tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        try:
            while True:
                data = self.sock.recv(65536)
                if not data:
                    return
                for m in rx.parse_buffer(data) or []:
                    self.stream.append(m)
                    if m.get_type() == "HIL_SENSOR":
                        msg = tx.hil_actuator_controls_encode(m.time_usec, [*self.controls] + [0.0] * 12,
                                                              1 | 128, 1)
                        self.sock.sendall(msg.pack(tx))
        except OSError as exc:  # the bridge closed the link: the end of the run
            self.error = exc

    def join(self) -> None:
        self._thread.join(timeout=10.0)
        assert not self._thread.is_alive(), "fake PX4 thread did not end"
        self.sock.close()


def fly_bridge(duration_s: float, controls: tuple[float, float, float, float] = (0.47, 0.47, 0.45, 0.45)
               ) -> tuple[list[Any], dict[int, PlantState], list[Any]]:
    """Run the bridge in lockstep against the fake PX4 for duration_s of sim time; returns the
    simulator-link stream PX4 received, the truth by PX4 time (us) of the HIL_SENSOR carrying
    it, and what went to PX4's offboard UDP port."""
    udp_px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp_px4.bind(("127.0.0.1", 0))
    udp_companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp_companion.bind(("127.0.0.1", 0))
    vehicle = load_vehicle(DEFAULT_VEHICLE_PATH)
    cfg = HilConfig(noise=QUIET, duration_s=duration_s, sim_port=0, stall_timeout_s=5.0,
                    offboard_ports=(udp_px4.getsockname()[1], udp_companion.getsockname()[1]))
    truth: dict[int, PlantState] = {}

    def record(b: HilBridge) -> None:
        truth[PX4_CLOCK_OFFSET_US + round(b.state.t_s * 1e6)] = b.state

    bridge = HilBridge(cfg, vehicle, default_scenario(vehicle.cable_length_m), on_step=record)
    truth[PX4_CLOCK_OFFSET_US + round(bridge.state.t_s * 1e6)] = bridge.state
    udp_rx: list[Any] = []
    try:
        bridge.listen()
        px4 = FakePx4(bridge.sim_port, controls)
        bridge.accept()
        bridge.run()
    finally:
        bridge.close()
    px4.join()
    udp_px4.settimeout(0.0)
    parser = mavlink.MAVLink(None)
    while True:
        try:
            data = udp_px4.recv(65536)
        except BlockingIOError:
            break
        udp_rx.extend(parser.parse_buffer(data) or [])
    udp_px4.close()
    udp_companion.close()
    return px4.stream, truth, udp_rx


def test_px4_reads_the_rounded_imu_counts_of_the_true_state() -> None:
    """Regression: the bridge sent the readings themselves, and PX4's truncation took up to one
    count off each towards zero (EKF2's tilt and velocity error on real PX4, docs/px4_tracking.md)."""
    stream, truth, _ = fly_bridge(0.4)
    sensors = [m for m in stream if m.get_type() == "HIL_SENSOR"]
    assert len(sensors) >= 90
    vehicle = load_vehicle(DEFAULT_VEHICLE_PATH)
    sc = default_scenario(vehicle.cable_length_m)
    model = SensorSuite(sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_m, vehicle.g_m_s2, QUIET,
                        np.random.default_rng(0))
    spinning = 0
    for m in sensors:
        imu = model.imu(truth[m.time_usec])  # the noise-free reading of that instant
        got_w = [px4_fifo_count(v, PX4_FIFO_GYRO_LSB_RAD_S) for v in (m.xgyro, m.ygyro, m.zgyro)]
        assert got_w == [round(v / PX4_FIFO_GYRO_LSB_RAD_S) for v in imu.gyro_frd_rad_s], m.time_usec
        got_a = [px4_fifo_count(v, PX4_FIFO_ACCEL_LSB_M_S2) for v in (m.xacc, m.yacc, m.zacc)]
        assert got_a == [round(v / PX4_FIFO_ACCEL_LSB_M_S2) for v in imu.accel_frd_m_s2], m.time_usec
        w_frd = flu_to_frd(truth[m.time_usec].uav_omega_flu_rad_s)
        assert np.allclose(imu.gyro_frd_rad_s, w_frd)
        spinning += max(abs(c) for c in got_w) > 2
    assert spinning > 20, "the uneven thrust should turn the vehicle"


def test_mocap_pose_follows_its_hil_sensor_on_the_simulator_link_with_that_instants_truth() -> None:
    """PX4's simulator_mavlink stamps an ODOMETRY with the time of the HIL_SENSOR before it: the
    pose must be the truth of that HIL_SENSOR's instant, and not go over the UDP offboard link."""
    stream, truth, udp_rx = fly_bridge(0.3)
    odoms = [(i, m) for i, m in enumerate(stream) if m.get_type() == "ODOMETRY"]
    assert len(odoms) >= 12  # 50 Hz over 0.3 s
    for i, m in odoms:
        before = stream[i - 1]
        while before.get_type() == "HIL_GPS":
            i -= 1
            before = stream[i - 1]
        assert before.get_type() == "HIL_SENSOR"
        assert m.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_VISION
        assert m.time_usec == before.time_usec
        s = truth[before.time_usec]
        n, e, d = enu_to_ned(s.uav_pos_enu_m)
        assert math.isclose(m.x, n, abs_tol=1e-6) and math.isclose(m.y, e, abs_tol=1e-6)
        assert math.isclose(m.z, d, abs_tol=1e-6)
        q = quat_enu_flu_to_ned_frd(s.uav_quat_wxyz)
        assert np.allclose(m.q, q, atol=1e-6)
    assert not [m for m in udp_rx if m.get_type() == "ODOMETRY"]
