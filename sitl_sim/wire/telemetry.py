"""The telemetry encoders: one method per message, from the plant state (ENU/FLU) to the wire
(NED/FRD), as PX4 fills these messages. Stateless apart from the pymavlink encoders and the
sequence counters they hold; the server decides what is due and when."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.frames import enu_to_ned, flu_to_frd, ned_to_enu, quat_enu_flu_to_ned_frd
from companion.algebra.quaternion import Quaternion
from sitl_sim.plant.physics import PlantState
from sitl_sim.plant.scenario import Scenario
from sitl_sim.px4.battery import Battery
from sitl_sim.px4.commander import yaw_of
from sitl_sim.wire.fastpack import FastPack
from sitl_sim.wire.messages import PX4_VERSION

__all__ = ["Telemetry", "time_ms"]

EARTH_RADIUS_M = 6378137.0
MAG_NED_GAUSS = (0.21, 0.015, 0.43)
NAN = float("nan")
_SENSORS_PRESENT = (
    1 | 2 | 4 | 8 | 32 | 1024 | 2048 | 4096 | 8192 | 16384 | 32768 | (1 << 21) | (1 << 25) | (1 << 28)
)
_BATTERY_SENSOR_BITS = (1 << 25) | (1 << 28)

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def time_ms(t_s: float) -> int:
    """Sim time as MAVLink's time_boot_ms (also the lockstep stamp)."""
    return round(t_s * 1000.0)


def _ned_attitude(s: PlantState) -> tuple[Quat, Vec3]:
    return quat_enu_flu_to_ned_frd(s.uav_quat_wxyz), flu_to_frd(s.uav_omega_flu_rad_s)


class Telemetry:
    """Encoders of the autopilot's (`mav`) and the load tracker's (`mav_load`) messages."""

    def __init__(self, mav: Any, mav_load: Any, scenario: Scenario, g_m_s2: float, epoch_us: int) -> None:
        self.mav = mav
        self.scenario = scenario
        self.g_m_s2 = g_m_s2
        self.epoch_us = epoch_us
        fp = FastPack
        self._system_time = fp(mav, mavlink.MAVLink_system_time_message)
        self._attitude_quaternion = fp(mav, mavlink.MAVLink_attitude_quaternion_message)
        self._attitude = fp(mav, mavlink.MAVLink_attitude_message)
        self._local_position_ned = fp(mav, mavlink.MAVLink_local_position_ned_message)
        self._global_position_int = fp(mav, mavlink.MAVLink_global_position_int_message)
        self._highres_imu = fp(mav, mavlink.MAVLink_highres_imu_message)
        self._odometry = fp(mav, mavlink.MAVLink_odometry_message)
        self._load_odometry = fp(mav_load, mavlink.MAVLink_odometry_message)

    def heartbeat(self, armed: bool, failsafe: bool, custom_mode: int) -> None:
        base = 29 | (128 if armed else 0)
        if armed:
            status = mavlink.MAV_STATE_CRITICAL if failsafe else mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        self.mav.send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, custom_mode, status, 3
            )
        )

    def sys_status(self, battery: Battery) -> None:
        present = _SENSORS_PRESENT
        health = present if battery.ok else present & ~_BATTERY_SENSOR_BITS
        self.mav.send(
            self.mav.sys_status_encode(
                present,
                present,
                health,
                250,
                int(battery.voltage_v * 1000),
                int(battery.current_a * 100),
                int(battery.remaining * 100),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def system_time(self, t_s: float) -> None:
        self._system_time.send(self.epoch_us + round(t_s * 1e6), time_ms(t_s))

    def attitude_quaternion(self, t_s: float, s: PlantState) -> None:
        q, w = _ned_attitude(s)
        self._attitude_quaternion.send(
            time_ms(t_s), q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0)
        )

    def attitude(self, t_s: float, s: PlantState) -> None:
        (qw, qx, qy, qz), w = _ned_attitude(s)
        roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        self._attitude.send(time_ms(t_s), roll, pitch, yaw, w[0], w[1], w[2])

    def local_position(self, t_s: float, s: PlantState) -> None:
        p, v = enu_to_ned(s.uav_pos_enu_m), enu_to_ned(s.uav_vel_enu_m_s)
        self._local_position_ned.send(time_ms(t_s), p[0], p[1], p[2], v[0], v[1], v[2])

    def latlon(self, pos_enu_m: Sequence[float]) -> tuple[int, int, int]:
        """WGS-84 lat, lon (1e-7 deg) and altitude (mm) of a local ENU position (flat earth)."""
        sc = self.scenario
        lat = sc.home_lat_deg + math.degrees(pos_enu_m[1] / EARTH_RADIUS_M)
        lon = sc.home_lon_deg + math.degrees(
            pos_enu_m[0] / (EARTH_RADIUS_M * math.cos(math.radians(sc.home_lat_deg)))
        )
        return round(lat * 1e7), round(lon * 1e7), round((sc.home_alt_m + pos_enu_m[2]) * 1000)

    def global_position(self, t_s: float, s: PlantState, home_enu_m: Vec3) -> None:
        lat, lon, alt = self.latlon(s.uav_pos_enu_m)
        v = enu_to_ned(s.uav_vel_enu_m_s)
        yaw_ned = math.pi / 2 - yaw_of(s.uav_quat_wxyz)
        hdg = round(math.degrees(yaw_ned) * 100) % 36000
        self._global_position_int.send(
            time_ms(t_s),
            lat,
            lon,
            alt,
            round((s.uav_pos_enu_m[2] - home_enu_m[2]) * 1000),  # above home, as PX4
            round(v[0] * 100),
            round(v[1] * 100),
            round(v[2] * 100),
            hdg,
        )

    def gps_raw(self, t_s: float, s: PlantState) -> None:
        """A healthy 3D fix at the vehicle's position (MAVSDK's raw_gps / gps_info read it)."""
        lat, lon, alt = self.latlon(s.uav_pos_enu_m)
        ve, vn = s.uav_vel_enu_m_s[0], s.uav_vel_enu_m_s[1]
        speed = math.hypot(ve, vn)
        cog = round(math.degrees(math.atan2(ve, vn)) * 100) % 36000 if speed > 0.2 else 65535
        self.mav.send(
            self.mav.gps_raw_int_encode(
                round(t_s * 1e6), 3, lat, lon, alt, 80, 120, round(speed * 100), cog, 12, alt,
                500, 800, 100, 0, 0,
            )
        )

    def home(self, t_s: float, home_enu_m: Vec3) -> None:
        lat, lon, alt = self.latlon(home_enu_m)
        x, y, z = enu_to_ned(home_enu_m)
        self.mav.send(
            self.mav.home_position_encode(
                lat, lon, alt, x, y, z, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, round(t_s * 1e6)
            )
        )

    def highres_imu(self, t_s: float, s: PlantState) -> None:
        q = Quaternion(*s.uav_quat_wxyz)
        a = s.uav_acc_enu_m_s2
        g = self.g_m_s2
        # specific force: what an accelerometer reads (gravity only, at rest on the ground)
        f_enu = (0.0, 0.0, g) if s.uav_on_ground else (a[0], a[1], a[2] + g)
        f_flu = q.rotate_inverse(f_enu)
        acc = flu_to_frd(f_flu)
        gyro = flu_to_frd(s.uav_omega_flu_rad_s)
        mag = flu_to_frd(q.rotate_inverse(ned_to_enu(MAG_NED_GAUSS)))
        alt = self.scenario.home_alt_m + s.uav_pos_enu_m[2]
        press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        self._highres_imu.send(
            round(t_s * 1e6),
            acc[0],
            acc[1],
            acc[2],
            gyro[0],
            gyro[1],
            gyro[2],
            mag[0],
            mag[1],
            mag[2],
            press,
            0.0,
            alt,
            25.0,
            0x1FFF,
            0,
        )

    def battery(self, battery: Battery) -> None:
        v_cell = int(battery.voltage_v / 3.0 * 1000)
        volts = [v_cell] * 3 + [65535] * 7
        self.mav.send(
            self.mav.battery_status_encode(
                0,
                mavlink.MAV_BATTERY_FUNCTION_ALL,
                mavlink.MAV_BATTERY_TYPE_LIPO,
                32767,
                volts,
                int(battery.current_a * 100),
                int(battery.consumed_mah),
                -1,
                int(battery.remaining * 100),
                0,
                mavlink.MAV_BATTERY_CHARGE_STATE_OK if battery.ok else mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
            )
        )

    def extended_sys_state(self, landed_state: int) -> None:
        self.mav.send(self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state))

    def odometry(self, t_s: float, s: PlantState) -> None:
        q, w = _ned_attitude(s)
        p = enu_to_ned(s.uav_pos_enu_m)
        v_body = flu_to_frd(Quaternion(*s.uav_quat_wxyz).rotate_inverse(s.uav_vel_enu_m_s))
        cov = [NAN] + [0.0] * 20
        self._odometry.send(
            round(t_s * 1e6),
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
            p[0],
            p[1],
            p[2],
            q,
            v_body[0],
            v_body[1],
            v_body[2],
            w[0],
            w[1],
            w[2],
            cov,
            cov,
            0,
            mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            100,
        )

    def load_odometry(self, t_meas_s: float, pos_enu_m: Vec3, vel_enu_m_s: Vec3) -> None:
        """The load tracker's ODOMETRY (its own component id): position and velocity only."""
        p, v = enu_to_ned(pos_enu_m), enu_to_ned(vel_enu_m_s)
        cov = [NAN] + [0.0] * 20
        self._load_odometry.send(
            round(t_meas_s * 1e6),
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_LOCAL_NED,
            p[0],
            p[1],
            p[2],
            (1.0, 0.0, 0.0, 0.0),
            v[0],
            v[1],
            v[2],
            0.0,
            0.0,
            0.0,
            cov,
            cov,
            0,
            mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
            100,
        )

    def cable(self, t_s: float, s: PlantState) -> None:
        ms = time_ms(t_s)
        self.mav.send(self.mav.named_value_float_encode(ms, b"CBL_TEN_N", float(s.cable_tension_n)))
        self.mav.send(self.mav.named_value_float_encode(ms, b"CBL_TAUT", 1.0 if s.cable_taut else 0.0))

    def autopilot_version(self) -> None:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        self.mav.send(
            self.mav.autopilot_version_encode(
                caps, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x53494D43_4152474F, [0] * 18
            )
        )
