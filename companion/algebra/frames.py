"""Frame conversions between the internal convention and MAVLink's.

Inside the project: inertial ENU (x east, y north, z up) and body FLU (x forward, y left,
z up along the thrust); quaternions Hamilton, w-first, rotating body vectors into the inertial
frame. MAVLink/PX4: inertial NED (x north, y east, z down) and body FRD (x forward, y right,
z down); the MAVLink attitude quaternion (q1..q4 = w, x, y, z) rotates FRD body vectors into
NED. Only the MAVLink boundary (companion.link, the sitl_sim server) calls these.

Plain tuples in and out; stdlib only (and the algebra's Hamilton product). Every map here is
its own inverse for vectors, and ENU↔NED, FLU↔FRD are proper rotations (half turns), so cross
products and angular velocities convert with the same formulas as positions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.algebra.quaternion import hamilton_product

Vec3 = tuple[float, float, float]
QuatWXYZ = tuple[float, float, float, float]

_S = math.sqrt(0.5)


def enu_to_ned(v: Sequence[float]) -> Vec3:
    """(east, north, up) → (north, east, down). Also for velocities, accelerations, forces."""
    return (float(v[1]), float(v[0]), -float(v[2]))


def ned_to_enu(v: Sequence[float]) -> Vec3:
    """(north, east, down) → (east, north, up)."""
    return (float(v[1]), float(v[0]), -float(v[2]))


def flu_to_frd(v: Sequence[float]) -> Vec3:
    """Body (forward, left, up) → (forward, right, down). Also for body rates and torques."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def frd_to_flu(v: Sequence[float]) -> Vec3:
    """Body (forward, right, down) → (forward, left, up)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


# R_ned_enu: half turn about (1, 1, 0)/√2 (sign chosen so identity maps to a w > 0 quaternion)
Q_NED_FROM_ENU: QuatWXYZ = (0.0, -_S, -_S, 0.0)
# R_flu_frd: half turn about body x
Q_FLU_FROM_FRD: QuatWXYZ = (0.0, 1.0, 0.0, 0.0)


def _sandwich(w: float, x: float, y: float, z: float) -> QuatWXYZ:
    """q_NE ⊗ q ⊗ q_LF: the two Hamilton products (the project's one product)."""
    a0, a1, a2, a3 = Q_NED_FROM_ENU
    b0, b1, b2, b3 = Q_FLU_FROM_FRD
    return hamilton_product(*hamilton_product(a0, a1, a2, a3, w, x, y, z), b0, b1, b2, b3)


def quat_enu_flu_to_ned_frd(q_wxyz: Sequence[float]) -> QuatWXYZ:
    """Attitude FLU→ENU  →  attitude FRD→NED (MAVLink's q):  q_ned_frd = q_NE ⊗ q ⊗ q_LF.

    Example: identity (facing east in ENU) → (√½, 0, 0, √½), i.e. yaw +90° in NED.
    Exact inverse of quat_ned_frd_to_enu_flu (no sign flips)."""
    w, x, y, z = q_wxyz
    return _sandwich(float(w), float(x), float(y), float(z))


def quat_ned_frd_to_enu_flu(q_wxyz: Sequence[float]) -> QuatWXYZ:
    """Attitude FRD→NED (MAVLink's q1..q4)  →  attitude FLU→ENU (internal)."""
    w, x, y, z = q_wxyz
    # both fixed quaternions square to −1, so the same sandwich inverts the map exactly
    return _sandwich(float(w), float(x), float(y), float(z))


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading: ENU yaw (from east, counter-clockwise) → NED yaw (from north, clockwise)."""
    return math.remainder(0.5 * math.pi - yaw_enu_rad, 2.0 * math.pi)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading: NED yaw (from north, clockwise) → ENU yaw (from east, counter-clockwise)."""
    return math.remainder(0.5 * math.pi - yaw_ned_rad, 2.0 * math.pi)


__all__ = [
    "Q_FLU_FROM_FRD",
    "Q_NED_FROM_ENU",
    "enu_to_ned",
    "flu_to_frd",
    "frd_to_flu",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_ned_frd_to_enu_flu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
]
