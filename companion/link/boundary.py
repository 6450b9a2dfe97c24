"""The MAVLink boundary: ENU/FLU inside, NED/FRD on the wire, newtons inside, normalised thrust out.

Every conversion between the internal convention (inertial ENU, body FLU, Hamilton w-first
quaternions rotating body → inertial) and MAVLink's (NED, FRD, quaternion rotating FRD → NED)
goes through here, and all of them call `companion.algebra.frames` — nothing here re-derives a rotation.

Thrust: PX4 takes a collective thrust normalised to 0..1. With a linear thrust curve whose hover
point is MPC_THR_HOVER for the bare vehicle (mass m_v),

    thrust_norm = thrust_n / (m_v g) · MPC_THR_HOVER

(`ThrustMapper`). The mapper clamps to [min_norm, max_norm] and *reports* every clamp: the
returned `ThrustSetpoint` carries `saturated` and the unclamped value, and the mapper counts
them; callers log it. MPC_THR_HOVER should be read from the autopilot by PARAM when available
(`ThrustMapper.with_hover`), else taken from the vehicle model / mission.

No sockets, no asyncio here: pure functions over tuples.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

from companion.algebra import frames
from companion.algebra.quaternion import hamilton_product
from companion.model.state import ZERO3, Command, QuatWXYZ, Vec3

log = logging.getLogger(__name__)

# SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK)
TYPEMASK_IGNORE_ROLL_RATE = 1
TYPEMASK_IGNORE_PITCH_RATE = 2
TYPEMASK_IGNORE_YAW_RATE = 4
TYPEMASK_IGNORE_THRUST = 64
TYPEMASK_IGNORE_ATTITUDE = 128
TYPEMASK_ATTITUDE_AND_THRUST = (
    TYPEMASK_IGNORE_ROLL_RATE | TYPEMASK_IGNORE_PITCH_RATE | TYPEMASK_IGNORE_YAW_RATE
)


# --- kinematic quantities -------------------------------------------------------------------


def pos_ned_to_enu(pos_ned_m: Vec3) -> Vec3:
    return frames.ned_to_enu(pos_ned_m)


def pos_enu_to_ned(pos_enu_m: Vec3) -> Vec3:
    return frames.enu_to_ned(pos_enu_m)


def vel_ned_to_enu(vel_ned_m_s: Vec3) -> Vec3:
    return frames.ned_to_enu(vel_ned_m_s)


def vel_enu_to_ned(vel_enu_m_s: Vec3) -> Vec3:
    return frames.enu_to_ned(vel_enu_m_s)


def rates_frd_to_flu(omega_frd_rad_s: Vec3) -> Vec3:
    return frames.frd_to_flu(omega_frd_rad_s)


def rates_flu_to_frd(omega_flu_rad_s: Vec3) -> Vec3:
    return frames.flu_to_frd(omega_flu_rad_s)


def quat_ned_frd_to_enu_flu(q_ned_frd_wxyz: QuatWXYZ) -> QuatWXYZ:
    return frames.quat_ned_frd_to_enu_flu(q_ned_frd_wxyz)


def quat_enu_flu_to_ned_frd(q_enu_flu_wxyz: QuatWXYZ) -> QuatWXYZ:
    return frames.quat_enu_flu_to_ned_frd(q_enu_flu_wxyz)


def normalize_quat(q: QuatWXYZ) -> QuatWXYZ:
    """Unit quaternion with w ≥ 0 (MAVLink consumers prefer the short form); raises on zero/NaN."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # unrolled: per control step
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q} cannot be normalised")
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


# --- thrust ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ThrustSetpoint:
    thrust_norm: float  # what goes on the wire, within [min_norm, max_norm]
    thrust_norm_raw: float  # before clamping
    saturated: bool  # True when the clamp changed the value (or the input was not finite)


class ThrustMapper:
    """Newtons → PX4 normalised thrust with a linear curve anchored at MPC_THR_HOVER for mass m_v."""

    def __init__(
        self,
        vehicle_mass_kg: float,
        thr_hover: float,
        g_m_s2: float = 9.81,
        min_norm: float = 0.0,
        max_norm: float = 1.0,
    ) -> None:
        if not (vehicle_mass_kg > 0.0 and math.isfinite(vehicle_mass_kg)):
            raise ValueError(f"vehicle mass must be > 0, got {vehicle_mass_kg}")
        if not (0.0 < thr_hover < 1.0):
            raise ValueError(f"MPC_THR_HOVER must be in (0, 1), got {thr_hover}")
        if not (0.0 <= min_norm < max_norm <= 1.0):
            raise ValueError(f"thrust limits must satisfy 0 <= min < max <= 1, got {min_norm}, {max_norm}")
        self.vehicle_mass_kg = vehicle_mass_kg
        self.thr_hover = thr_hover
        self.g_m_s2 = g_m_s2
        self.min_norm = min_norm
        self.max_norm = max_norm
        self.saturation_count = 0
        self._n_per_norm = vehicle_mass_kg * g_m_s2 / thr_hover

    def with_hover(self, thr_hover: float) -> ThrustMapper:
        """The same mapper re-anchored at an MPC_THR_HOVER read from the autopilot."""
        return ThrustMapper(self.vehicle_mass_kg, thr_hover, self.g_m_s2, self.min_norm, self.max_norm)

    @property
    def max_thrust_n(self) -> float:
        """Thrust at max_norm: the most the mapper will ever ask for."""
        return self.max_norm * self._n_per_norm

    def newton_to_norm(self, thrust_n: float) -> ThrustSetpoint:
        return ThrustSetpoint(*self.map_newton(thrust_n))

    def map_newton(self, thrust_n: float) -> tuple[float, float, bool]:
        """`newton_to_norm`'s (thrust_norm, thrust_norm_raw, saturated) as a plain tuple, for the
        per-step boundary (no ThrustSetpoint built); counts a saturation the same way."""
        raw = thrust_n / self._n_per_norm if math.isfinite(thrust_n) else math.nan
        if not math.isfinite(raw):
            self.saturation_count += 1
            return (self.min_norm, raw, True)
        clamped = min(self.max_norm, max(self.min_norm, raw))
        if clamped != raw:
            self.saturation_count += 1
            return (clamped, raw, True)
        return (clamped, raw, False)

    def norm_to_newton(self, thrust_norm: float) -> float:
        return thrust_norm * self._n_per_norm

    def hover_norm_with_load(self, load_mass_kg: float) -> float:
        """Normalised thrust to hover the vehicle plus a hanging load (pre-flight margin check)."""
        return (self.vehicle_mass_kg + load_mass_kg) * self.g_m_s2 / self._n_per_norm


# --- a whole setpoint -----------------------------------------------------------------------


class AttitudeTargetNedFrd(NamedTuple):
    """The fields of SET_ATTITUDE_TARGET in MAVLink's frames (a typed NamedTuple: one is built
    every control step, and a frozen dataclass's __init__ costs twice as much)."""

    quat_ned_frd_wxyz: QuatWXYZ
    body_rate_frd_rad_s: Vec3
    thrust_norm: float
    type_mask: int
    saturated: bool
    thrust_norm_raw: float


def rotated_ahead(quat_wxyz: QuatWXYZ, theta_flu_rad: Vec3) -> QuatWXYZ:
    """q ⊗ exp(θ/2), normalised (w ≥ 0): `quat_wxyz` rotated by θ (rad) about its own body axes.

    Plain floats, once per control step: the same operations in the same order as
    `Quaternion(*q) * Quaternion.from_rotation_vector(θ)` (bit for bit; tests/test_boundary.py
    checks it against companion.algebra), without building the Quaternion objects."""
    hx, hy, hz = 0.5 * theta_flu_rad[0], 0.5 * theta_flu_rad[1], 0.5 * theta_flu_rad[2]
    th = math.hypot(hx, hy, hz)
    f = 1.0 - th * th / 6.0 if th < 1e-4 else math.sin(th) / th  # sinc, exact at 0 (th ≥ 0)
    a0, a1, a2, a3 = quat_wxyz
    return normalize_quat(hamilton_product(a0, a1, a2, a3, math.cos(th), hx * f, hy * f, hz * f))


def attitude_lead(quat_wxyz: QuatWXYZ, rate_ff_flu_rad_s: Vec3, att_p_gains: Vec3) -> QuatWXYZ:
    """Carry a body-rate feed-forward through an attitude-only setpoint.

    PX4 ignores the body rates of SET_ATTITUDE_TARGET when a quaternion is given; its attitude
    loop is a P law on the quaternion error, ω_sp ≈ K_p ⊙ e (MC_ROLL_P, MC_PITCH_P, MC_YAW_P).
    Rotating the setpoint ahead by θ = ω_ff ⊘ K_p in the body frame, q' = q ⊗ exp(θ/2), makes
    that loop command ω_sp ≈ K_p ⊙ e + ω_ff (exact to first order in the error), so the
    autopilot receives the feed-forward without honouring rates. FLU in, FLU out (θ has the
    same components in FLU and FRD up to the axis flips, which frames handles at the wire).
    """
    (w0, w1, w2), (k0, k1, k2) = rate_ff_flu_rad_s, att_p_gains
    theta = (w0 / k0 if k0 > 0.0 else 0.0, w1 / k1 if k1 > 0.0 else 0.0, w2 / k2 if k2 > 0.0 else 0.0)
    if not (theta[0] or theta[1] or theta[2]):
        return quat_wxyz
    return rotated_ahead(quat_wxyz, theta)


def body_rotation_vector(q_from_wxyz: QuatWXYZ, q_to_wxyz: QuatWXYZ) -> Vec3:
    """θ (rad, body axes of `q_from`) with q_to = q_from ⊗ exp(θ/2), the short way round."""
    # q_from* ⊗ q_to on plain floats (per control step; Quaternion(...).conj() * Quaternion(...))
    a0, a1, a2, a3 = q_from_wxyz
    b0, b1, b2, b3 = q_to_wxyz
    w, x, y, z = hamilton_product(a0, -a1, -a2, -a3, b0, b1, b2, b3)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


# The lead's defaults. The low-pass takes the measurement noise out of the differenced setpoint
# (a 50 ms constant passes the attitude motion the mission asks for, < 2 Hz). The cap bounds how
# far ahead a setpoint is ever rotated: 0.05 rad ≈ 3°. On paper_sim1 the lead is 0.004 rad at
# the 90th percentile and 0.03 at the 99th (0.11 at the mode changes), so the cap leaves a good
# link alone; over 20 % loss + 20 ms ± 5 ms it is what lets the flights finish (4/4 against 3/4
# at 0.12 rad, docs/experiments/lead_lossy_link.py, docs/fly.md). A gap longer than
# `max_gap_s` between samples (a blackout) restarts the estimate at zero.
LEAD_TAU_S = 0.05
LEAD_MAX_RAD = 0.05
LEAD_MAX_GAP_S = 0.2


class SetpointRateLead:
    """The attitude lead from the setpoint's *measured* rate of change.

    The controllers' own `body_rate_ff_flu_rad_s` is the derivative of the attitude setpoint
    along the *designed* closed loop (Ḟ from the designed error dynamics). When the vehicle does
    not follow that design (a softer autopilot, MC_*_P = 4 on a stock PX4, or a late link) the
    designed Ḟ stays non-zero while the setpoint stands still, and folded into the attitude
    by θ = ω/K_p it rotates the setpoint back against the feedback: on a real PX4 23.6° of
    pitch asked for, 0.9° sent, and Setup never converged. Here ω is instead the rate at which
    the setpoint really moves (the body-frame rotation between successive setpoints over the
    sample time, low-passed with `tau_s`), so a setpoint that stands still gets no lead for any
    K_p, and one that moves at ω reaches PX4's P law as K_p e + ω (`attitude_lead`), with the
    lead angle capped at `max_lead_rad`. Stateful: one per flight, fed every control step.
    """

    def __init__(
        self,
        att_p_gains: Vec3,
        *,
        tau_s: float = LEAD_TAU_S,
        max_lead_rad: float = LEAD_MAX_RAD,
        max_gap_s: float = LEAD_MAX_GAP_S,
    ) -> None:
        if not all(math.isfinite(k) and k > 0.0 for k in att_p_gains):
            raise ValueError(f"attitude P gains must be positive, got {att_p_gains}")
        self.att_p_gains = att_p_gains
        self.tau_s = tau_s
        self.max_lead_rad = max_lead_rad
        self.max_gap_s = max_gap_s
        self.rate_flu_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self._prev: tuple[QuatWXYZ, float] | None = None

    def lead(self, quat_wxyz: QuatWXYZ, t_s: float) -> QuatWXYZ:
        """The setpoint `quat_wxyz` of time `t_s` (s), rotated ahead by the lead."""
        quat_wxyz = normalize_quat(quat_wxyz)
        prev, self._prev = self._prev, (quat_wxyz, t_s)
        if prev is None:
            self.rate_flu_rad_s = ZERO3
            return quat_wxyz
        dt = t_s - prev[1]
        if not (0.0 < dt <= self.max_gap_s):
            self.rate_flu_rad_s = ZERO3
            return quat_wxyz
        d0, d1, d2 = body_rotation_vector(prev[0], quat_wxyz)
        a = dt / (self.tau_s + dt)
        r0, r1, r2 = self.rate_flu_rad_s
        r0, r1, r2 = r0 + a * (d0 / dt - r0), r1 + a * (d1 / dt - r1), r2 + a * (d2 / dt - r2)
        self.rate_flu_rad_s = (r0, r1, r2)
        k0, k1, k2 = self.att_p_gains
        t0, t1, t2 = r0 / k0, r1 / k1, r2 / k2
        n = math.sqrt(t0 ** 2 + t1 ** 2 + t2 ** 2)
        if n == 0.0:
            return quat_wxyz
        cap = self.max_lead_rad
        if n > cap:
            t0, t1, t2 = t0 * cap / n, t1 * cap / n, t2 * cap / n
        return rotated_ahead(quat_wxyz, (t0, t1, t2))


def attitude_target_from_command(
    cmd: Command,
    mapper: ThrustMapper,
    send_body_rates: bool = False,
) -> AttitudeTargetNedFrd:
    """Convert a controller Command (ENU/FLU, newtons) to a SET_ATTITUDE_TARGET (NED/FRD, 0..1).

    With `send_body_rates` the body-rate feed-forward is sent too (type_mask 0); by default only
    attitude + thrust (type_mask 7), which is what PX4 honours when a quaternion is given (a
    lead, `SetpointRateLead`, is applied to the attitude first: `attitude_target`).
    """
    return attitude_target(cmd.quat_wxyz, cmd.thrust_n, cmd.body_rate_ff_flu_rad_s, mapper, send_body_rates)


def attitude_target(
    quat_flu_wxyz: QuatWXYZ,
    thrust_n: float,
    body_rate_ff_flu_rad_s: Vec3,
    mapper: ThrustMapper,
    send_body_rates: bool = False,
) -> AttitudeTargetNedFrd:
    """`attitude_target_from_command` from a Command's fields (the mission step passes the led
    attitude here without building a second Command)."""
    q = normalize_quat(frames.quat_enu_flu_to_ned_frd(normalize_quat(quat_flu_wxyz)))
    norm, raw, saturated = mapper.map_newton(thrust_n)
    if send_body_rates:
        return AttitudeTargetNedFrd(q, rates_flu_to_frd(body_rate_ff_flu_rad_s), norm, 0, saturated, raw)
    return AttitudeTargetNedFrd(q, ZERO3, norm, TYPEMASK_ATTITUDE_AND_THRUST, saturated, raw)


def command_from_attitude_target(
    quat_ned_frd_wxyz: QuatWXYZ, thrust_norm: float, mapper: ThrustMapper
) -> Command:
    """The inverse of `attitude_target_from_command` (for tests and log replay)."""
    return Command(
        quat_wxyz=normalize_quat(quat_ned_frd_to_enu_flu(quat_ned_frd_wxyz)),
        thrust_n=mapper.norm_to_newton(thrust_norm),
    )
