"""State intake: MAVLink telemetry in, a `CargoState` (ENU/FLU) out, with staleness per source.

Sources (all from the vehicle's system id):
- vehicle attitude: ATTITUDE_QUATERNION (q1..q4 = w,x,y,z FRD→NED, body rates FRD), or the
  vehicle's ODOMETRY (component = the autopilot's);
- vehicle position/velocity: LOCAL_POSITION_NED, or the vehicle's ODOMETRY;
- load position/velocity: ODOMETRY from the load's source (`load_sysid`, default the vehicle's,
  and `load_compid`: a motion-capture bridge, or sitl-sim's load component). When `load_compid`
  is None, the first component other than the autopilot's that sends an accepted ODOMETRY
  becomes the load's source, and stays it.

Load samples are trusted only when plausible (docs/security.md; the thresholds are the fields of
`LoadChecks`), each test against the last
*accepted* sample so that rejected ones neither refresh the stream's staleness nor move its
reference (a spoofer cannot keep a dead stream alive, nor poison a live one):
- signed, when `LoadChecks.require_signed` (the backend verified its signature:
  `companion.link.signing.signature_verified`);
- the sample time rises, and by no more than the vehicle's own sample clock advanced since the
  last accepted load sample plus `max_clock_lead_s` (no jumping ahead into the future);
- within `cable_length_m` + `distance_tol_m` of the UAV (when the cable length is given);
- within `max_jump_m` + ½·`max_accel_m_s2`·dt² of where the last accepted sample's
  velocity predicts it (dt = sample-time step);
- the first accepted sample needs `acquire_samples` consecutive samples that agree with
  each other under the same jump test.
Rejections are counted per reason in `load_rejected`.
ODOMETRY velocities are honoured in the frame its `child_frame_id` names (MAV_FRAME_BODY_FRD:
rotated into NED with the message's own quaternion; MAV_FRAME_LOCAL_NED: as is).

Time: `CargoState.t_s` is the autopilot's sample time (time_boot_ms / time_usec, in seconds) of
the newest vehicle sample, so the same code runs in real time and in lockstep. Positions of the
vehicle and the load sampled at different instants are aligned to that time by extrapolating
with their own velocities (at most `max_extrapolation_s`; 0 disables it).

Staleness (for the failsafes) is measured on the receiving side's clock (`clock`, monotonic by
default): seconds since the last message of each source arrived.

Cable estimate: direction q_c from the load to the UAV (up when hanging; docs/conventions.md)
from the two aligned positions, and its rate from the same positions by a backward difference
passed through a first-order low-pass filter of time constant `cable_rate_tau_s` (discretised
exactly: y += (1 − e^(−dt/τ))(x − y)). For a slowly varying rate the estimate lags by
dt·e^(−dt/τ)/(1 − e^(−dt/τ)) + dt/2 (filter + backward difference; dt = the update interval),
≈ τ when dt ≪ τ: 0.0204 s at 100 Hz and 0.0200 s at 250 Hz with the default τ = 0.02 s
(tests/test_intake.py checks it on a swinging pendulum).
`CableEstimate.rate_kin_1_s` is the lag-free kinematic rate (I − q_c q_cᵀ)(v_v − v_l)/|d| from
the reported velocities, logged beside it. The controllers do not use either: they take the
positions and velocities in CargoState; the estimate feeds the swing-angle failsafe and the logs.

No sockets, no asyncio: `handle(msg)` takes a pymavlink-like message object (`get_type()`,
`get_srcSystem()`, `get_srcComponent()` and the message's fields as attributes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.algebra.quaternion import Quaternion
from companion.link import boundary
from companion.link.signing import signature_verified
from companion.model.state import CargoState, QuatWXYZ, Vec3
from companion.model.vec3 import norm3, sub3

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_BODY_NED = 8  # legacy PX4 senders use it for body velocities too

SOURCES = ("attitude", "position", "load")
LOAD_REJECT_REASONS = ("unsigned", "stale_time", "clock_jump", "no_vehicle", "too_far", "jump")


@dataclass(frozen=True, slots=True)
class CableEstimate:
    dir_enu: Vec3  # unit vector from the load to the UAV
    rate_enu_1_s: Vec3  # filtered derivative of dir_enu (lag ≈ tau + dt/2)
    rate_kin_1_s: Vec3  # kinematic rate from the reported velocities (no lag)
    length_m: float  # |T_v − T_l|
    swing_deg: float  # angle between dir_enu and +z


@dataclass(slots=True)
class _Sample:
    t_sample_s: float  # autopilot time of the sample
    t_rx_s: float  # receiver clock when it arrived
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def _extrap(s: _Sample, t_s: float, max_dt_s: float) -> Vec3:
    dt = t_s - s.t_sample_s
    if max_dt_s <= 0.0 or abs(dt) > max_dt_s:
        return s.pos_enu_m
    p, v = s.pos_enu_m, s.vel_enu_m_s
    return (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)


@dataclass(frozen=True, slots=True)
class LoadChecks:
    """When a load sample is plausible (module docstring); `cable_length_m` None skips the
    distance test. `acquire_samples` below 1 counts as 1."""

    cable_length_m: float | None = None
    distance_tol_m: float = 0.5
    max_jump_m: float = 0.5
    max_accel_m_s2: float = 30.0
    max_clock_lead_s: float = 0.25
    acquire_samples: int = 1
    require_signed: bool = False


class StateIntake:
    def __init__(
        self,
        vehicle_sysid: int = 1,
        vehicle_compid: int = 1,
        load_compid: int | None = None,
        cable_rate_tau_s: float = 0.02,
        max_extrapolation_s: float = 0.05,
        clock: Callable[[], float] = time.monotonic,
        *,
        load_sysid: int | None = None,
        load_checks: LoadChecks | None = None,
    ) -> None:
        self.vehicle_sysid = vehicle_sysid
        self.vehicle_compid = vehicle_compid
        self.load_compid = load_compid
        self.load_sysid = vehicle_sysid if load_sysid is None else load_sysid
        self.load_checks = load_checks or LoadChecks()
        self.load_rejected: dict[str, int] = {r: 0 for r in LOAD_REJECT_REASONS}
        self._load_candidate: tuple[_Sample, int] | None = None  # before the first acceptance
        self._vehicle_t_at_load_s: float | None = None  # vehicle sample time at the last load
        self.cable_rate_tau_s = cable_rate_tau_s
        self.max_extrapolation_s = max_extrapolation_s
        self._clock = clock
        self._t_rx: dict[str, float] = {}
        self._att_t_sample_s = 0.0
        self._quat: QuatWXYZ | None = None
        self._omega_flu: Vec3 = (0.0, 0.0, 0.0)
        self._vehicle: _Sample | None = None
        self._load: _Sample | None = None
        self._cable: CableEstimate | None = None
        self._cable_prev: tuple[float, Vec3] | None = None
        self._cable_rate: Vec3 = (0.0, 0.0, 0.0)
        self.counts: dict[str, int] = {s: 0 for s in SOURCES}
        self.rejected = 0  # messages with NaN/zero quaternions etc.
        self.other_odometry_compids: set[int] = set()  # ODOMETRY seen from neither vehicle nor load

    # --- feeding ---------------------------------------------------------------------------

    def handle(self, msg: Any, t_rx_s: float | None = None) -> str | None:
        """Take one message; return which source it updated ("attitude", "position", "load",
        "vehicle_odometry") or None when it is not a state message for us."""
        kind = msg.get_type()
        comp = msg.get_srcComponent()
        sysid = msg.get_srcSystem()
        if kind == "ODOMETRY" and sysid == self.load_sysid and comp != self.vehicle_compid:
            t_rx = self._clock() if t_rx_s is None else t_rx_s
            if self.load_compid is None or comp == self.load_compid:
                return self._load_odometry(msg, t_rx)
            self.other_odometry_compids.add(comp)
            return None
        if sysid != self.vehicle_sysid:
            return None
        t_rx = self._clock() if t_rx_s is None else t_rx_s
        if kind == "ODOMETRY":
            if comp == self.vehicle_compid:
                return self._vehicle_odometry(msg, t_rx)
            self.other_odometry_compids.add(comp)
            return None
        if comp != self.vehicle_compid:
            return None
        if kind == "ATTITUDE_QUATERNION":
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
            rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            if not self._set_attitude(q, rates, msg.time_boot_ms * 1e-3, t_rx):
                return None
            return "attitude"
        if kind == "LOCAL_POSITION_NED":
            pos = (msg.x, msg.y, msg.z)
            vel = (msg.vx, msg.vy, msg.vz)
            if not _finite(*pos, *vel):
                self.rejected += 1
                return None
            self._vehicle = _Sample(
                msg.time_boot_ms * 1e-3, t_rx, boundary.pos_ned_to_enu(pos), boundary.vel_ned_to_enu(vel)
            )
            self._mark("position", t_rx)
            self._update_cable()
            return "position"
        return None

    def _mark(self, source: str, t_rx: float) -> None:
        self._t_rx[source] = t_rx
        self.counts[source] += 1

    def _set_attitude(self, q_ned_frd: QuatWXYZ, rates_frd: Vec3, t_sample_s: float, t_rx: float) -> bool:
        if not _finite(*q_ned_frd, *rates_frd):
            self.rejected += 1
            return False
        try:
            q_ned_frd = boundary.normalize_quat(q_ned_frd)
        except ValueError:
            self.rejected += 1
            return False
        self._quat = boundary.normalize_quat(boundary.quat_ned_frd_to_enu_flu(q_ned_frd))
        self._omega_flu = boundary.rates_frd_to_flu(rates_frd)
        self._att_t_sample_s = t_sample_s
        self._mark("attitude", t_rx)
        return True

    @staticmethod
    def _odometry_pos_vel(msg: Any) -> tuple[Vec3, Vec3] | None:
        pos_ned = (msg.x, msg.y, msg.z)
        vel = (msg.vx, msg.vy, msg.vz)
        q = tuple(msg.q)
        if not _finite(*pos_ned, *vel):
            return None
        if msg.child_frame_id in (MAV_FRAME_BODY_FRD, MAV_FRAME_BODY_NED):
            if not _finite(*q):
                return None
            try:
                qn = boundary.normalize_quat((q[0], q[1], q[2], q[3]))
            except ValueError:
                return None
            vel = Quaternion(*qn).rotate(vel)  # FRD body → NED
        return boundary.pos_ned_to_enu(pos_ned), boundary.vel_ned_to_enu(vel)

    def _vehicle_odometry(self, msg: Any, t_rx: float) -> str | None:
        pv = self._odometry_pos_vel(msg)
        if pv is None:
            self.rejected += 1
            return None
        t_sample = msg.time_usec * 1e-6
        q = tuple(msg.q)
        rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not self._set_attitude((q[0], q[1], q[2], q[3]), rates, t_sample, t_rx):
            return None
        self._vehicle = _Sample(t_sample, t_rx, pv[0], pv[1])
        self._mark("position", t_rx)
        self._update_cable()
        return "vehicle_odometry"

    def _load_odometry(self, msg: Any, t_rx: float) -> str | None:
        if self.load_checks.require_signed and not signature_verified(msg):
            self.load_rejected["unsigned"] += 1
            return None
        pv = self._odometry_pos_vel(msg)
        if pv is None:
            self.rejected += 1
            return None
        sample = _Sample(msg.time_usec * 1e-6, t_rx, pv[0], pv[1])
        reason = self._implausible_load(sample)
        if reason is not None:
            self.load_rejected[reason] += 1
            return None
        if self._load is None:
            cand = self._load_candidate
            n = 1
            if cand is not None and self._jump_reason(cand[0], sample) is None:
                n = cand[1] + 1
            if n < self.load_checks.acquire_samples:
                self._load_candidate = (sample, n)
                return None
            self._load_candidate = None
        if self.load_compid is None:
            self.load_compid = int(msg.get_srcComponent())  # the first accepted source stays it
        self._load = sample
        self._vehicle_t_at_load_s = None if self._vehicle is None else self._vehicle.t_sample_s
        self._mark("load", t_rx)
        self._update_cable()
        return "load"

    def _implausible_load(self, s: _Sample) -> str | None:
        """Why sample `s` cannot be the load (None when it can), judged against the UAV and the
        last accepted load sample only."""
        last, checks = self._load, self.load_checks
        if last is not None:
            if s.t_sample_s <= last.t_sample_s:
                return "stale_time"
            if self._vehicle is not None and self._vehicle_t_at_load_s is not None:
                vehicle_advance = self._vehicle.t_sample_s - self._vehicle_t_at_load_s
                if s.t_sample_s - last.t_sample_s > vehicle_advance + checks.max_clock_lead_s:
                    return "clock_jump"
        if checks.cable_length_m is not None:
            if self._vehicle is None:
                return "no_vehicle"
            pv = _extrap(self._vehicle, s.t_sample_s, self.max_extrapolation_s)
            if norm3(sub3(pv, s.pos_enu_m)) > checks.cable_length_m + checks.distance_tol_m:
                return "too_far"
        return None if last is None else self._jump_reason(last, s)

    def _jump_reason(self, ref: _Sample, s: _Sample) -> str | None:
        dt = max(0.0, s.t_sample_s - ref.t_sample_s)
        p, v = ref.pos_enu_m, ref.vel_enu_m_s
        predicted = (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)
        checks = self.load_checks
        allowed = checks.max_jump_m + 0.5 * checks.max_accel_m_s2 * dt * dt
        return "jump" if norm3(sub3(s.pos_enu_m, predicted)) > allowed else None

    # --- cable -----------------------------------------------------------------------------

    def _update_cable(self) -> None:
        if self._vehicle is None or self._load is None:
            return
        t = max(self._vehicle.t_sample_s, self._load.t_sample_s)
        pv = _extrap(self._vehicle, t, self.max_extrapolation_s)
        pl = _extrap(self._load, t, self.max_extrapolation_s)
        d = sub3(pv, pl)
        length = norm3(d)
        if length < 1e-6:
            return
        qc = (d[0] / length, d[1] / length, d[2] / length)
        # filtered backward difference of q_c
        if self._cable_prev is not None:
            t_prev, qc_prev = self._cable_prev
            dt = t - t_prev
            if dt > 1e-6:
                raw = ((qc[0] - qc_prev[0]) / dt, (qc[1] - qc_prev[1]) / dt, (qc[2] - qc_prev[2]) / dt)
                a = 1.0 if self.cable_rate_tau_s <= 0.0 else 1.0 - math.exp(-dt / self.cable_rate_tau_s)
                r = self._cable_rate
                self._cable_rate = (
                    r[0] + a * (raw[0] - r[0]),
                    r[1] + a * (raw[1] - r[1]),
                    r[2] + a * (raw[2] - r[2]),
                )
            elif dt < 0.0:
                return
        if self._cable_prev is None or t > self._cable_prev[0]:
            self._cable_prev = (t, qc)
        dv = sub3(self._vehicle.vel_enu_m_s, self._load.vel_enu_m_s)
        along = dv[0] * qc[0] + dv[1] * qc[1] + dv[2] * qc[2]
        kin = (
            (dv[0] - along * qc[0]) / length,
            (dv[1] - along * qc[1]) / length,
            (dv[2] - along * qc[2]) / length,
        )
        swing = math.degrees(math.acos(max(-1.0, min(1.0, qc[2]))))
        self._cable = CableEstimate(qc, self._cable_rate, kin, length, swing)

    # --- reading ---------------------------------------------------------------------------

    @property
    def cable(self) -> CableEstimate | None:
        return self._cable

    @property
    def has_vehicle(self) -> bool:
        return self._quat is not None and self._vehicle is not None

    @property
    def has_load(self) -> bool:
        return self._load is not None

    def staleness_s(self, now_s: float | None = None) -> dict[str, float]:
        """Seconds since each source last arrived (inf if never)."""
        now = self._clock() if now_s is None else now_s
        return {s: (now - self._t_rx[s]) if s in self._t_rx else math.inf for s in SOURCES}

    def state(self) -> CargoState | None:
        """The newest complete state, or None until attitude, position and load have all arrived."""
        if self._quat is None or self._vehicle is None or self._load is None:
            return None
        t = max(self._vehicle.t_sample_s, self._att_t_sample_s)
        return CargoState(
            t_s=t,
            uav_pos_enu_m=_extrap(self._vehicle, t, self.max_extrapolation_s),
            uav_vel_enu_m_s=self._vehicle.vel_enu_m_s,
            uav_quat_wxyz=self._quat,
            uav_omega_flu_rad_s=self._omega_flu,
            load_pos_enu_m=_extrap(self._load, t, self.max_extrapolation_s),
            load_vel_enu_m_s=self._load.vel_enu_m_s,
        )
