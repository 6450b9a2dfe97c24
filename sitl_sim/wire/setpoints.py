"""Offboard setpoints off the wire: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED decoded,
checked (finite, a usable type_mask, a unit quaternion) and converted to ENU/FLU, as PX4 reads
them. A message that fails a check gives a `Rejection` (a STATUSTEXT key and text) instead; a
thrust clamped to [0, 1] is accepted with one."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.frames import frd_to_flu, ned_to_enu, quat_ned_frd_to_enu_flu

__all__ = ["Rejection", "Setpoint", "decode_attitude_target", "decode_position_target"]

Vec3 = tuple[float, float, float]


@dataclass(slots=True)
class Setpoint:
    kind: str  # "att", "rates" or "pos"
    quat_enu_flu: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    thrust_norm: float = 0.0
    rates_flu: Vec3 = (0.0, 0.0, 0.0)
    use_att: bool = True
    pos_enu: Vec3 | None = None
    vel_enu: Vec3 = (0.0, 0.0, 0.0)
    acc_enu: Vec3 = (0.0, 0.0, 0.0)
    yaw_enu: float | None = None
    yaw_rate: float | None = None


@dataclass(frozen=True, slots=True)
class Rejection:
    """A STATUSTEXT about a setpoint (refused, or clamped): `key` rate-limits it, `text` is what
    PX4 says."""

    key: str
    text: str


def _finite(vals: list[float]) -> bool:
    return all(math.isfinite(v) for v in vals)


def decode_attitude_target(
    m: Any, rate_ff: bool, held_thrust_norm: float
) -> tuple[Setpoint | None, list[Rejection]]:
    """The setpoint of a SET_ATTITUDE_TARGET (None if refused) and the warnings to send.

    `rate_ff` (SIM_ATT_RATE_FF): body rates next to a quaternion become a feed-forward (PX4
    1.14+ ignores them); `held_thrust_norm` is the thrust kept when the mask ignores thrust."""
    tm = m.type_mask
    use_rates = (tm & 0b111) == 0
    use_thrust = not tm & 64
    use_att = not tm & 128
    vals: list[float] = []
    if use_att:
        vals += list(m.q)
    if use_rates:
        vals += [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate]
    if use_thrust:
        vals.append(m.thrust)
    if not _finite(vals):
        return None, [Rejection("nan", "Offboard: setpoint with NaN/Inf rejected")]
    if not use_att and not use_rates:
        return None, [Rejection("mask", "Offboard: attitude target ignores both attitude and rates")]
    sp = Setpoint(kind="att" if use_att else "rates", use_att=use_att)
    warnings: list[Rejection] = []
    if use_att:
        qn = math.sqrt(sum(v * v for v in m.q))
        if not 0.5 < qn < 1.5:
            return None, [Rejection("quat", f"Offboard: invalid attitude quaternion (norm {qn:.3g})")]
        sp.quat_enu_flu = quat_ned_frd_to_enu_flu(tuple(v / qn for v in m.q))
    if use_rates and (not use_att or rate_ff):
        sp.rates_flu = frd_to_flu((m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate))
    if use_thrust:
        thr = float(m.thrust)
        if thr < 0.0 or thr > 1.0:
            warnings.append(Rejection("thrust", f"Offboard: thrust {thr:.3g} clamped to [0, 1]"))
            thr = min(1.0, max(0.0, thr))
        sp.thrust_norm = thr
    else:
        sp.thrust_norm = held_thrust_norm
    return sp, warnings


def decode_position_target(m: Any) -> Setpoint | Rejection:
    """The setpoint of a SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED frame only), or why not."""
    if m.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        return Rejection("frame", f"Offboard: frame {m.coordinate_frame} not supported (use LOCAL_NED)")
    tm = m.type_mask
    use_pos = (tm & 0b111) == 0
    use_vel = (tm & 0b111000) == 0
    use_acc = (tm & 0b111000000) == 0
    use_yaw = not tm & 1024
    use_yaw_rate = not tm & 2048
    vals: list[float] = []
    if use_pos:
        vals += [m.x, m.y, m.z]
    if use_vel:
        vals += [m.vx, m.vy, m.vz]
    if use_acc:
        vals += [m.afx, m.afy, m.afz]
    if use_yaw:
        vals.append(m.yaw)
    if use_yaw_rate:
        vals.append(m.yaw_rate)
    if not _finite(vals):
        return Rejection("nan", "Offboard: setpoint with NaN/Inf rejected")
    if not (use_pos or use_vel):
        return Rejection("mask", "Offboard: position target without position or velocity")
    sp = Setpoint(kind="pos")
    if use_pos:
        sp.pos_enu = ned_to_enu((m.x, m.y, m.z))
    if use_vel:
        sp.vel_enu = ned_to_enu((m.vx, m.vy, m.vz))
    if use_acc:
        sp.acc_enu = ned_to_enu((m.afx, m.afy, m.afz))
    if use_yaw:
        sp.yaw_enu = math.remainder(0.5 * math.pi - m.yaw, 2.0 * math.pi)
    if use_yaw_rate:
        sp.yaw_rate = -float(m.yaw_rate)
    return sp
