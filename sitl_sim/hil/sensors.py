"""Sensor models for PX4's simulator_mavlink contract: IMU, magnetometer, barometer, GPS, mocap.

Pure: plant state in (ENU/FLU, SI), sensor readings out (FRD/NED and the units HIL_SENSOR /
HIL_GPS carry); noise from one seeded numpy Generator. No I/O, no MAVLink objects.

Magnetic field: a tilted geocentric dipole (IGRF-13 degree-1 coefficients, 2025). At PX4's default
home (47.40 N, 8.55 E) it gives 0.485 G total and 65.8 deg inclination, against the World Magnetic
Model's ~0.48 G and ~64 deg: inside EKF2's checks (+-0.2 G strength, +-20 deg inclination). A
dipole's declination is not the real one (-13.7 deg there against WMM's ~+3 deg), so GPS mode tells
EKF2 the dipole's declination (`dipole_declination_deg`, EKF2_DECL_TYPE 0 + EKF2_MAG_DECL); mocap
mode does not fuse the magnetometer (yaw from external vision).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from companion.algebra.frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd
from sitl_sim.plant.physics import PlantState
from sitl_sim.plant.types import QuatWXYZ, Vec3

__all__ = [
    "FIELDS_ACCEL",
    "FIELDS_BARO",
    "FIELDS_GYRO",
    "FIELDS_MAG",
    "PX4_FIFO_ACCEL_LSB_M_S2",
    "PX4_FIFO_GYRO_LSB_RAD_S",
    "GpsSample",
    "ImuSample",
    "MocapSample",
    "NoiseConfig",
    "SensorSuite",
    "dipole_declination_deg",
    "dipole_field_ned_gauss",
    "pressure_hpa",
    "px4_fifo_value",
]

FIELDS_ACCEL = 0b111
FIELDS_GYRO = 0b111000
FIELDS_MAG = 0b111000000
FIELDS_BARO = 0b1101000000000  # abs_pressure, pressure_alt, temperature

EARTH_RADIUS_M = 6378137.0
# IGRF-13 (2025) degree-1 Gauss coefficients, nT
_G10, _G11, _H11 = -29350.0, -1410.3, 4545.5


def dipole_field_ned_gauss(lat_deg: float, lon_deg: float) -> Vec3:
    """Earth's field (north, east, down) in gauss at the surface from the tilted dipole."""
    theta = math.radians(90.0 - lat_deg)  # colatitude
    phi = math.radians(lon_deg)
    c = _G11 * math.cos(phi) + _H11 * math.sin(phi)
    b_r = 2.0 * (_G10 * math.cos(theta) + c * math.sin(theta))
    b_theta = _G10 * math.sin(theta) - c * math.cos(theta)
    b_phi = _G11 * math.sin(phi) - _H11 * math.cos(phi)
    nt_to_gauss = 1e-5
    return (-b_theta * nt_to_gauss, b_phi * nt_to_gauss, -b_r * nt_to_gauss)


def dipole_declination_deg(lat_deg: float, lon_deg: float) -> float:
    n, e, _ = dipole_field_ned_gauss(lat_deg, lon_deg)
    return math.degrees(math.atan2(e, n))


# PX4's simulator_mavlink turns IMU 0 of HIL_SENSOR into a simulated FIFO of int16 counts,
# `count = value / LSB` by C++'s float-to-integer conversion, which truncates toward zero: every
# reading loses up to one count towards zero (a dead band of +-1 count around zero, and on a
# smoothly varying signal half a count of bias against its sign). The counts (PX4 constants):
PX4_FIFO_GYRO_LSB_RAD_S = math.radians(2000.0 / 32768.0)  # 1.065e-3 rad/s
PX4_FIFO_ACCEL_LSB_M_S2 = 9.80665 / 2048.0  # CONSTANTS_ONE_G / 2048 = 4.79e-3 m/s^2


def px4_fifo_value(x: float, lsb: float) -> float:
    """The value to send for reading `x` so that PX4's truncating conversion gives the count a
    rounding ADC gives, round(x / lsb): the count's centre moved half a count away from zero
    (never exactly on an integer count, so float32 rounding cannot tip it into the next one)."""
    c = round(x / lsb)
    if c == 0:
        return 0.0
    return (c + (0.5 if c > 0 else -0.5)) * lsb


def pressure_hpa(alt_amsl_m: float) -> float:
    """International Standard Atmosphere (troposphere) static pressure."""
    return float(1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588)


@dataclass(frozen=True, slots=True)
class NoiseConfig:
    """Noise sigmas and sensor timing. Defaults: jMAVSim's IMU/mag noise, a u-blox-class GPS."""

    accel_m_s2: float = 0.05
    gyro_rad_s: float = 0.01
    accel_bias_m_s2: float = 0.02  # sigma of the constant bias drawn at start (per axis)
    gyro_bias_rad_s: float = 0.002
    mag_gauss: float = 0.005
    baro_hpa: float = 0.02
    gps_rate_hz: float = 10.0
    gps_delay_s: float = 0.1
    gps_pos_m: float = 0.3  # sigma of a first-order Gauss-Markov position error (horizontal)
    gps_alt_m: float = 0.5
    gps_tau_s: float = 10.0
    gps_vel_m_s: float = 0.05
    gps_eph_cm: int = 60
    gps_epv_cm: int = 90
    mocap_rate_hz: float = 50.0
    mocap_pos_m: float = 0.001
    mocap_latency_s: float = 0.0


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One HIL_SENSOR: FRD body axes, accel m/s^2 (specific force), gyro rad/s, mag gauss,
    pressure hPa, pressure altitude m AMSL, temperature degC, and the fields_updated bits."""

    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    mag_frd_gauss: Vec3
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One HIL_GPS, already in its wire units (degE7, mm, cm/s, cm)."""

    lat_e7: int
    lon_e7: int
    alt_mm: int
    eph_cm: int
    epv_cm: int
    vel_cm_s: int
    vn_cm_s: int
    ve_cm_s: int
    vd_cm_s: int
    cog_cdeg: int
    satellites: int


@dataclass(frozen=True, slots=True)
class MocapSample:
    """A motion-capture pose of the UAV: time it was measured, NED position, NED→FRD quaternion."""

    t_meas_s: float
    pos_ned_m: Vec3
    quat_ned_frd: QuatWXYZ


def _rot_inv(q: QuatWXYZ, v: Vec3) -> Vec3:
    """Rotate v by the inverse of unit quaternion q (w-first)."""
    w, x, y, z = q[0], -q[1], -q[2], -q[3]
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


class SensorSuite:
    """All sensors of one simulated vehicle; call `imu` every physics step, `gps`/`mocap` when due."""

    def __init__(self, home_lat_deg: float, home_lon_deg: float, home_alt_m: float, g_m_s2: float,
                 noise: NoiseConfig, rng: np.random.Generator) -> None:
        self.home = (home_lat_deg, home_lon_deg, home_alt_m)
        self.g_m_s2 = g_m_s2
        self.noise = noise
        self.rng = rng
        self.mag_ned_gauss = dipole_field_ned_gauss(home_lat_deg, home_lon_deg)
        self.accel_bias = tuple(float(b) for b in rng.normal(0.0, noise.accel_bias_m_s2, 3))
        self.gyro_bias = tuple(float(b) for b in rng.normal(0.0, noise.gyro_bias_rad_s, 3))
        self._gps_err = np.zeros(3)  # Gauss-Markov position error, NED m
        self._hist: deque[tuple[float, Vec3, Vec3, QuatWXYZ]] = deque()  # t, pos ENU, vel ENU, q

    def _n3(self, sigma: float) -> np.ndarray:
        return self.rng.normal(0.0, sigma, 3) if sigma > 0 else np.zeros(3)

    def record(self, s: PlantState) -> None:
        """Keep the truth history the delayed sensors (GPS, mocap) read; call once per step."""
        self._hist.append((s.t_s, s.uav_pos_enu_m, s.uav_vel_enu_m_s, s.uav_quat_wxyz))
        horizon = max(self.noise.gps_delay_s, self.noise.mocap_latency_s) + 0.05
        while len(self._hist) > 2 and self._hist[1][0] < s.t_s - horizon:
            self._hist.popleft()

    def _delayed(self, t_s: float, delay_s: float) -> tuple[float, Vec3, Vec3, QuatWXYZ]:
        chosen = self._hist[0]
        for item in self._hist:
            if item[0] <= t_s - delay_s + 1e-9:
                chosen = item
            else:
                break
        return chosen

    def imu(self, s: PlantState) -> ImuSample:
        nz = self.noise
        g = self.g_m_s2
        a = s.uav_acc_enu_m_s2
        if s.uav_on_ground:
            a = (0.0, 0.0, 0.0)
        f_flu = _rot_inv(s.uav_quat_wxyz, (a[0], a[1], a[2] + g))
        f_frd = flu_to_frd(f_flu)
        w_frd = flu_to_frd(s.uav_omega_flu_rad_s)
        na, ng, nm = self._n3(nz.accel_m_s2), self._n3(nz.gyro_rad_s), self._n3(nz.mag_gauss)
        q_nf = quat_enu_flu_to_ned_frd(s.uav_quat_wxyz)
        m_frd = _rot_inv(q_nf, self.mag_ned_gauss)
        alt = self.home[2] + s.uav_pos_enu_m[2]
        p = pressure_hpa(alt) + (float(self.rng.normal(0.0, nz.baro_hpa)) if nz.baro_hpa > 0 else 0.0)
        ab, gb = self.accel_bias, self.gyro_bias
        return ImuSample(
            accel_frd_m_s2=(f_frd[0] + ab[0] + float(na[0]), f_frd[1] + ab[1] + float(na[1]),
                            f_frd[2] + ab[2] + float(na[2])),
            gyro_frd_rad_s=(w_frd[0] + gb[0] + float(ng[0]), w_frd[1] + gb[1] + float(ng[1]),
                            w_frd[2] + gb[2] + float(ng[2])),
            mag_frd_gauss=(m_frd[0] + float(nm[0]), m_frd[1] + float(nm[1]), m_frd[2] + float(nm[2])),
            abs_pressure_hpa=p,
            pressure_alt_m=44330.0 * (1.0 - (p / 1013.25) ** 0.190263),
            temperature_c=15.0 - 0.0065 * alt,
            fields_updated=FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO,
        )

    def gps(self, t_s: float) -> GpsSample:
        """The GPS fix PX4 receives at t_s: the truth of gps_delay_s ago plus correlated error."""
        nz = self.noise
        _, pos, vel, _ = self._delayed(t_s, nz.gps_delay_s)
        dt = 1.0 / nz.gps_rate_hz
        a = math.exp(-dt / nz.gps_tau_s) if nz.gps_tau_s > 0 else 0.0
        sig = np.array([nz.gps_pos_m, nz.gps_pos_m, nz.gps_alt_m])
        drive = math.sqrt(max(0.0, 1.0 - a * a)) * self.rng.normal(0.0, 1.0, 3) * sig
        self._gps_err = a * self._gps_err + drive
        n, e, d = enu_to_ned(pos)
        n += float(self._gps_err[0])
        e += float(self._gps_err[1])
        d += float(self._gps_err[2])
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        dv = self._n3(nz.gps_vel_m_s)
        vn, ve, vd = (float(c) + float(w) for c, w in zip(enu_to_ned(vel), dv, strict=True))
        ground = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) if ground > 0.2 else 65535
        return GpsSample(
            lat_e7=round(lat * 1e7), lon_e7=round(lon * 1e7), alt_mm=round((alt0 - d) * 1000),
            eph_cm=nz.gps_eph_cm, epv_cm=nz.gps_epv_cm, vel_cm_s=round(ground * 100),
            vn_cm_s=round(vn * 100), ve_cm_s=round(ve * 100), vd_cm_s=round(vd * 100),
            cog_cdeg=int(cog) % 65536, satellites=10,
        )

    def mocap(self, t_s: float) -> MocapSample:
        """The UAV pose a motion-capture system reports at t_s (latency and position noise)."""
        nz = self.noise
        t_meas, pos, _, q = self._delayed(t_s, nz.mocap_latency_s)
        n = self._n3(nz.mocap_pos_m)
        p = enu_to_ned(pos)
        return MocapSample(t_meas, (p[0] + float(n[0]), p[1] + float(n[1]), p[2] + float(n[2])),
                           quat_enu_flu_to_ned_frd(q))
