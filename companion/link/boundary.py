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

The per-step chain (the lead, four normalisations, ENU/FLU → NED/FRD, the thrust map) is one
compiled call (numba via companion.jit; `CARGO_DQ_NO_JIT=1` runs the same functions as Python):
`SetpointRateLead.setpoint`. Each formula is written once, as a compiled function (`_..._k`),
and the Python API (`normalize_quat`, `rotated_ahead`, `body_rotation_vector`,
`SetpointRateLead.lead`, `ThrustMapper.map_newton`, `attitude_target`) calls it; the results are
the floats of the plain-Python chain this replaced, bit for bit (tests/test_boundary.py checks
them against companion.algebra's Quaternion).

No sockets, no asyncio here: pure functions over tuples.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from companion.algebra import frames
from companion.algebra.quaternion import hamilton_product
from companion.jit import jit
from companion.model.named_tuples import from_fields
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
    """frames.quat_ned_frd_to_enu_flu, compiled (the same two products: every attitude that
    comes in, and every setpoint the offline inner loop reads back)."""
    w, x, y, z = q_ned_frd_wxyz
    return _sandwich_k(float(w), float(x), float(y), float(z))


def quat_enu_flu_to_ned_frd(q_enu_flu_wxyz: QuatWXYZ) -> QuatWXYZ:
    return frames.quat_enu_flu_to_ned_frd(q_enu_flu_wxyz)


# --- the compiled formulas ------------------------------------------------------------------

_qmul = jit(hamilton_product)
# MAVLink's attitude from ours and back: q_NE ⊗ q ⊗ q_LF (companion.algebra.frames; the same two
# products, compiled here (`_sandwich_k`) for the per-step chain and the telemetry, frames'
# functions serve every other caller)
_NE0, _NE1, _NE2, _NE3 = frames.Q_NED_FROM_ENU
_LF0, _LF1, _LF2, _LF3 = frames.Q_FLU_FROM_FRD
_QUAT4 = tuple[bool, QuatWXYZ]


@jit
def _sandwich_k(w: float, x: float, y: float, z: float) -> QuatWXYZ:
    """q_NE ⊗ q ⊗ q_LF: frames' sandwich, which maps NED/FRD to ENU/FLU and back (both fixed
    quaternions square to −1)."""
    a0, a1, a2, a3 = _qmul(_NE0, _NE1, _NE2, _NE3, w, x, y, z)
    return _qmul(a0, a1, a2, a3, _LF0, _LF1, _LF2, _LF3)


@jit
def _normalized_k(w: float, x: float, y: float, z: float) -> _QUAT4:
    """(ok, q/|q| with w ≥ 0); ok False (and zeros) for a zero or non-finite quaternion."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        return False, (0.0, 0.0, 0.0, 0.0)
    s = 1.0 / n if w >= 0.0 else -1.0 / n
    return True, (w * s, x * s, y * s, z * s)


@jit
def _two_prod_k(a: float, b: float) -> tuple[float, float]:
    """a·b as p + e exactly (Dekker's product with Veltkamp's split; no overflow assumed)."""
    p = a * b
    c = 134217729.0 * a  # 2^27 + 1
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@jit
def _two_sum_k(a: float, b: float) -> tuple[float, float]:
    """a + b as s + e exactly (Knuth's two-sum)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@jit
def _hypot3_k(x: float, y: float, z: float) -> float:
    """|(x, y, z)| rounded as CPython's math.hypot (correctly rounded: scaled by a power of two
    to a largest component in [0.5, 1), the squares and their sum in double-double, then one
    Newton correction of the square root); numba has no 3-argument hypot, and sqrt(x² + y² + z²)
    differs from it in the last bit for ~1 in 5 vectors."""
    ax, ay, az = abs(x), abs(y), abs(z)
    if math.isinf(ax) or math.isinf(ay) or math.isinf(az):
        return math.inf
    m = ax if ax > ay else ay
    m = m if m > az else az
    if math.isnan(x) or math.isnan(y) or math.isnan(z):
        return math.nan
    if m == 0.0:
        return 0.0
    e = math.frexp(m)[1]
    x, y, z = math.ldexp(x, -e), math.ldexp(y, -e), math.ldexp(z, -e)  # exact: powers of two
    p1, e1 = _two_prod_k(x, x)
    p2, e2 = _two_prod_k(y, y)
    p3, e3 = _two_prod_k(z, z)
    s, f = _two_sum_k(p1, p2)
    s, g = _two_sum_k(s, p3)
    s, lo = _two_sum_k(s, e1 + e2 + e3 + f + g)
    h = math.sqrt(s)
    hh, he = _two_prod_k(h, h)
    return math.ldexp(h + (((s - hh) - he) + lo) / (2.0 * h), e)


@jit
def _rotated_ahead_k(a0: float, a1: float, a2: float, a3: float, t0: float, t1: float, t2: float) -> _QUAT4:
    """(ok, q ⊗ exp(θ/2) normalised): see `rotated_ahead`."""
    hx, hy, hz = 0.5 * t0, 0.5 * t1, 0.5 * t2
    th = _hypot3_k(hx, hy, hz)
    f = 1.0 - th * th / 6.0 if th < 1e-4 else math.sin(th) / th  # sinc, exact at 0 (th ≥ 0)
    b0, b1, b2, b3 = _qmul(a0, a1, a2, a3, math.cos(th), hx * f, hy * f, hz * f)
    return _normalized_k(b0, b1, b2, b3)


@jit
def _body_rotation_vector_k(a0: float, a1: float, a2: float, a3: float,
                            b0: float, b1: float, b2: float, b3: float) -> Vec3:
    """See `body_rotation_vector`."""
    w, x, y, z = _qmul(a0, -a1, -a2, -a3, b0, b1, b2, b3)  # q_from* ⊗ q_to
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


@jit
def _thrust_k(thrust_n: float, n_per_norm: float, min_norm: float,
              max_norm: float) -> tuple[float, float, bool]:
    """(thrust_norm, thrust_norm_raw, saturated): see `ThrustMapper.map_newton`."""
    raw = thrust_n / n_per_norm if math.isfinite(thrust_n) else math.nan
    if not math.isfinite(raw):
        return (min_norm, raw, True)
    lo = raw if raw > min_norm else min_norm  # max(min_norm, raw) of Python: the first on a tie
    clamped = lo if lo < max_norm else max_norm  # min(max_norm, lo)
    return (clamped, raw, clamped != raw)


@jit
def _wire_quat_k(w: float, x: float, y: float, z: float) -> _QUAT4:
    """(ok, the SET_ATTITUDE_TARGET quaternion): normalised, FLU→ENU → FRD→NED, normalised."""
    ok, q = _normalized_k(w, x, y, z)
    if not ok:
        return ok, q
    b0, b1, b2, b3 = _sandwich_k(q[0], q[1], q[2], q[3])
    return _normalized_k(b0, b1, b2, b3)


@jit
def _setpoint_k(w: float, x: float, y: float, z: float, thrust_n: float, n_per_norm: float,
                min_norm: float, max_norm: float) -> tuple[bool, QuatWXYZ, float, float, bool]:
    """(ok, wire quaternion, thrust_norm, thrust_norm_raw, saturated): see `attitude_target`."""
    ok, q = _wire_quat_k(w, x, y, z)
    norm, raw, sat = _thrust_k(thrust_n, n_per_norm, min_norm, max_norm)
    return ok, q, norm, raw, sat


def normalize_quat(q: QuatWXYZ) -> QuatWXYZ:
    """Unit quaternion with w ≥ 0 (MAVLink consumers prefer the short form); raises on zero/NaN."""
    ok, out = _normalized_k(q[0], q[1], q[2], q[3])
    if not ok:
        raise ValueError(f"quaternion {q} cannot be normalised")
    return out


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
    def n_per_norm(self) -> float:
        """Newtons per unit of normalised thrust (the curve's slope)."""
        return self._n_per_norm

    @property
    def max_thrust_n(self) -> float:
        """Thrust at max_norm: the most the mapper will ever ask for."""
        return self.max_norm * self._n_per_norm

    def newton_to_norm(self, thrust_n: float) -> ThrustSetpoint:
        return ThrustSetpoint(*self.map_newton(thrust_n))

    def map_newton(self, thrust_n: float) -> tuple[float, float, bool]:
        """`newton_to_norm`'s (thrust_norm, thrust_norm_raw, saturated) as a plain tuple, for the
        per-step boundary (no ThrustSetpoint built); counts a saturation the same way."""
        out = _thrust_k(thrust_n, self._n_per_norm, self.min_norm, self.max_norm)
        if out[2]:
            self.saturation_count += 1
        return out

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


_attitude_target_ned_frd = from_fields(AttitudeTargetNedFrd)


def rotated_ahead(quat_wxyz: QuatWXYZ, theta_flu_rad: Vec3) -> QuatWXYZ:
    """q ⊗ exp(θ/2), normalised (w ≥ 0): `quat_wxyz` rotated by θ (rad) about its own body axes.

    Plain floats, once per control step: the same operations in the same order as
    `Quaternion(*q) * Quaternion.from_rotation_vector(θ)` (bit for bit; tests/test_boundary.py
    checks it against companion.algebra), without building the Quaternion objects."""
    a0, a1, a2, a3 = quat_wxyz
    ok, q = _rotated_ahead_k(a0, a1, a2, a3, theta_flu_rad[0], theta_flu_rad[1], theta_flu_rad[2])
    if not ok:
        raise ValueError(f"quaternion {quat_wxyz} rotated by {theta_flu_rad} cannot be normalised")
    return q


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
    a0, a1, a2, a3 = q_from_wxyz
    b0, b1, b2, b3 = q_to_wxyz
    return _body_rotation_vector_k(a0, a1, a2, a3, b0, b1, b2, b3)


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
        # the state and constants the compiled step reads and writes (layout: _LEAD_*)
        st = np.zeros(_LEAD_LEN)
        st[_LEAD_GAINS:_LEAD_GAINS + 3] = att_p_gains
        st[_LEAD_TAU], st[_LEAD_CAP], st[_LEAD_GAP] = tau_s, max_lead_rad, max_gap_s
        st[_LEAD_TWO] = 2.0
        self._st: npt.NDArray[np.float64] = st
        self._mapper: ThrustMapper | None = None  # the mapper whose curve is in the state

    @property
    def rate_flu_rad_s(self) -> Vec3:
        """The low-passed rate of the setpoint (rad/s, body FLU) of the last sample."""
        st = self._st
        return (float(st[_LEAD_RATE]), float(st[_LEAD_RATE + 1]), float(st[_LEAD_RATE + 2]))

    def lead(self, quat_wxyz: QuatWXYZ, t_s: float) -> QuatWXYZ:
        """The setpoint `quat_wxyz` of time `t_s` (s), rotated ahead by the lead."""
        w, x, y, z = quat_wxyz
        ok, q = _lead_k(self._st, w, x, y, z, t_s)
        if not ok:
            raise ValueError(f"quaternion {quat_wxyz} cannot be normalised")
        return q

    def kernel_state(self, mapper: ThrustMapper) -> npt.NDArray[np.float64] | None:
        """The state `_led_setpoint_k` reads and updates, when it holds `mapper`'s thrust curve
        (a `setpoint` with it came before), else None: for a caller that runs the kernel itself."""
        return self._st if mapper is self._mapper else None

    def setpoint(self, quat_wxyz: QuatWXYZ, t_s: float, thrust_n: float,
                 mapper: ThrustMapper) -> AttitudeTargetNedFrd:
        """`attitude_target(self.lead(quat_wxyz, t_s), thrust_n, ZERO3, mapper)` in one compiled
        call: the mission step's boundary (the same floats, the same saturation count)."""
        st = self._st
        if mapper is not self._mapper:
            st[_LEAD_THRUST], st[_LEAD_THRUST + 1], st[_LEAD_THRUST + 2] = (
                mapper.n_per_norm, mapper.min_norm, mapper.max_norm)
            self._mapper = mapper
        w, x, y, z = quat_wxyz
        ok, q, norm, raw, saturated = _led_setpoint_k(st, w, x, y, z, t_s, thrust_n)
        if not ok:
            raise ValueError(f"quaternion {quat_wxyz} cannot be normalised")
        if saturated:
            mapper.saturation_count += 1
        return _attitude_target_ned_frd((q, ZERO3, norm, TYPEMASK_ATTITUDE_AND_THRUST, saturated, raw))


# SetpointRateLead's state array: whether a sample came before (0/1), its normalised quaternion
# and time, the low-passed rate (FLU), the gains, τ, the cap, the longest gap, the exponent 2.0
# (a value, so that the compiled |θ| squares with pow as the Python law did, `t ** 2`, not t·t:
# the two differ in the last bit for ~1 in 1000 numbers), and the thrust curve (n_per_norm,
# min_norm, max_norm) of the mapper `setpoint` was last given
_LEAD_HAD, _LEAD_PREV, _LEAD_PREV_T, _LEAD_RATE = 0, 1, 5, 6
_LEAD_GAINS, _LEAD_TAU, _LEAD_CAP, _LEAD_GAP, _LEAD_TWO, _LEAD_THRUST = 9, 12, 13, 14, 15, 16
_LEAD_LEN = 19


@jit
def _lead_k(st: npt.NDArray[np.float64], w: float, x: float, y: float, z: float, t_s: float) -> _QUAT4:
    """(ok, the led setpoint) for the setpoint q of time t_s; updates the state `st`. See
    `SetpointRateLead`: the rate is the body-frame rotation from the previous (normalised)
    setpoint over the sample time, low-passed with τ; the lead θ = rate ⊘ K_p, capped at |θ| =
    cap; no lead for the first sample, after a gap (dt ∉ (0, max_gap]) or for a zero rate."""
    ok, q = _normalized_k(w, x, y, z)
    if not ok:
        return ok, q
    q0, q1, q2, q3 = q
    had = st[_LEAD_HAD] != 0.0
    p = _LEAD_PREV
    p0, p1, p2, p3 = float(st[p]), float(st[p + 1]), float(st[p + 2]), float(st[p + 3])
    dt = t_s - float(st[_LEAD_PREV_T])
    st[_LEAD_HAD], st[p], st[p + 1], st[p + 2], st[p + 3], st[_LEAD_PREV_T] = 1.0, q0, q1, q2, q3, t_s
    if not had or not (0.0 < dt <= float(st[_LEAD_GAP])):
        st[_LEAD_RATE], st[_LEAD_RATE + 1], st[_LEAD_RATE + 2] = 0.0, 0.0, 0.0
        return ok, q
    d0, d1, d2 = _body_rotation_vector_k(p0, p1, p2, p3, q0, q1, q2, q3)
    a = dt / (float(st[_LEAD_TAU]) + dt)
    r = _LEAD_RATE
    r0, r1, r2 = float(st[r]), float(st[r + 1]), float(st[r + 2])
    r0, r1, r2 = r0 + a * (d0 / dt - r0), r1 + a * (d1 / dt - r1), r2 + a * (d2 / dt - r2)
    st[r], st[r + 1], st[r + 2] = r0, r1, r2
    k = _LEAD_GAINS
    t0, t1, t2 = r0 / float(st[k]), r1 / float(st[k + 1]), r2 / float(st[k + 2])
    two = float(st[_LEAD_TWO])
    n = math.sqrt(t0 ** two + t1 ** two + t2 ** two)
    if n == 0.0:
        return ok, q
    cap = float(st[_LEAD_CAP])
    if n > cap:
        t0, t1, t2 = t0 * cap / n, t1 * cap / n, t2 * cap / n
    return _rotated_ahead_k(q0, q1, q2, q3, t0, t1, t2)


@jit
def _led_setpoint_k(st: npt.NDArray[np.float64], w: float, x: float, y: float, z: float, t_s: float,
                    thrust_n: float) -> tuple[bool, QuatWXYZ, float, float, bool]:
    """`SetpointRateLead.setpoint`: the lead, then `_setpoint_k` with the state's thrust curve."""
    ok, q = _lead_k(st, w, x, y, z, t_s)
    if not ok:
        return ok, q, 0.0, 0.0, False
    return _setpoint_k(q[0], q[1], q[2], q[3], thrust_n, float(st[_LEAD_THRUST]),
                       float(st[_LEAD_THRUST + 1]), float(st[_LEAD_THRUST + 2]))


def warm_up() -> None:
    """Compile (or load from numba's cache) the per-step kernels, so that a flight's first
    control step does not wait for them."""
    lead = SetpointRateLead((1.0, 1.0, 1.0))
    mapper = ThrustMapper(1.0, 0.5)
    for t in (0.0, 0.01):
        lead.setpoint((1.0, 0.0, 0.0, 0.0), t, 1.0, mapper)
    attitude_target((1.0, 0.0, 0.0, 0.0), 1.0, ZERO3, mapper)
    body_rotation_vector((1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    normalize_quat((1.0, 0.0, 0.0, 0.0))
    quat_ned_frd_to_enu_flu((1.0, 0.0, 0.0, 0.0))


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
    w, x, y, z = quat_flu_wxyz
    m = mapper
    ok, q, norm, raw, saturated = _setpoint_k(w, x, y, z, thrust_n, m.n_per_norm, m.min_norm, m.max_norm)
    if not ok:
        raise ValueError(f"quaternion {quat_flu_wxyz} cannot be normalised")
    if saturated:
        m.saturation_count += 1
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
