"""The cargo-UAV model in the project's convention, with the paper's sign slips corrected.

Pure core: plain floats and tuples, no I/O. Used only for the controllers' model-based terms
(feed-forward, force split); the simulator (`sitl_sim.plant.physics`) is derived independently and a
test compares the two.

Convention (docs/conventions.md, docs/control.md): inertial ENU (z up, gravity −g e3), body FLU
(z along thrust), quaternions Hamilton w-first rotating body vectors into the inertial frame.
The unit cable vector `q_c` points **from the load to the UAV** (up when the load hangs), so

    T_v = T_l + l q_c                                    (paper eq:Tv and Tl)

and with the UAV thrust vector F (= R e3 f, inertial, gravity NOT included), tension t ≥ 0:

    m (T̈_l + g e3)           = (q_c·F + m_v l |q̇_c|²) q_c
    m_v l (q̈_c + |q̇_c|² q_c) = (I − q_c q_cᵀ) F = −q_c × (q_c × F)
    t                        = (m_l / m)(q_c·F + m_v l |q̇_c|²)        (taut only while t > 0)

(the paper's eq:Tl_ddot and eq:qc_ddot carry the opposite signs of the |q̇_c|² and
q_c × q_c × F terms; NOTES.md point 1). Slack: the UAV is a free rigid body and the load rests
on the ground or falls freely.

Rigid-body DQ dynamics (paper eq:motion equations, after Wang 2013): pose q̂ = r + ½ r T^b ε
(T^b the position in the body frame), body twist ξ̂ = ω + v^b ε with v^b = ω × T^b + Ṫ^b = Rᵀ Ṫ
(the body-frame velocity). Its derivative is

    ξ̂̇ = J⁻¹(τ − ω × Jω) + (Rᵀ(F/m_v − g e3) − ω × v^b) ε

which is F̂ + û of eq:motion equations written with the gravity and the ω × v^b term explicit.
"""

from __future__ import annotations

import math

from companion.algebra.quaternion import rotate_wxyz
from companion.model.state import CargoParams, QuatWXYZ, Vec3

__all__ = [
    "E3",
    "add3",
    "body_twist",
    "cable_state",
    "cable_state_flat",
    "cross3",
    "dot3",
    "hover_thrust_n",
    "norm3",
    "rigid_body_twist_derivative",
    "rotate",
    "rotate_inverse",
    "scale3",
    "slack_accelerations",
    "sub3",
    "swing_angle_rad",
    "taut_accelerations",
    "taut_uav_acceleration",
]

E3: Vec3 = (0.0, 0.0, 1.0)


from companion.model.vec3 import add3, cross3, dot3, norm3, scale3, sub3  # noqa: E402


def rotate(q: QuatWXYZ, v: Vec3) -> Vec3:
    """R(q) v for a unit quaternion (w, x, y, z): body → inertial (Quaternion.rotate)."""
    return rotate_wxyz(q, v)


def rotate_inverse(q: QuatWXYZ, v: Vec3) -> Vec3:
    """R(q)ᵀ v: inertial → body."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


# --- cable geometry ------------------------------------------------------------------------------


def cable_state_flat(
    px: float, py: float, pz: float, vx: float, vy: float, vz: float,
    lx: float, ly: float, lz: float, lvx: float, lvy: float, lvz: float,
) -> tuple[float, float, float, float, float, float, float]:
    """`cable_state` on flat floats (UAV position, velocity, load position, velocity): (q_c(3),
    q̇_c(3), distance). The one implementation: cable_state calls it and the DQ load kernel
    (companion.control.kernels) compiles it."""
    dx, dy, dz = px - lx, py - ly, pz - lz
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n < 1e-9:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, n
    qx, qy, qz = dx / n, dy / n, dz / n
    ux, uy, uz = vx - lvx, vy - lvy, vz - lvz
    r = qx * ux + qy * uy + qz * uz
    return qx, qy, qz, (ux - r * qx) / n, (uy - r * qy) / n, (uz - r * qz) / n, n


def cable_state(
    uav_pos_enu_m: Vec3, uav_vel_enu_m_s: Vec3, load_pos_enu_m: Vec3, load_vel_enu_m_s: Vec3
) -> tuple[Vec3, Vec3, float]:
    """Measured cable direction q_c (load → UAV, unit), its rate q̇_c and the distance |T_v − T_l|.

    q̇_c is the tangential part of the relative velocity divided by the distance (exact for a
    taut cable; for a slack one it is the rate of the unit direction). Degenerate distance
    (< 1e-9 m) gives q_c = e3, q̇_c = 0."""
    p, v, lp, lv = uav_pos_enu_m, uav_vel_enu_m_s, load_pos_enu_m, load_vel_enu_m_s
    qx, qy, qz, dqx, dqy, dqz, n = cable_state_flat(p[0], p[1], p[2], v[0], v[1], v[2],
                                                    lp[0], lp[1], lp[2], lv[0], lv[1], lv[2])
    return (qx, qy, qz), (dqx, dqy, dqz), n


def swing_angle_rad(q_c: Vec3) -> float:
    """Angle between the cable (load → UAV) and the vertical e3."""
    return math.acos(max(-1.0, min(1.0, q_c[2] / max(norm3(q_c), 1e-12))))


def hover_thrust_n(params: CargoParams, taut: bool = True) -> float:
    """Thrust that holds hover: m g with the load hanging, m_v g with the cable slack."""
    return (params.m_total_kg if taut else params.m_v_kg) * params.g_m_s2


# --- taut and slack dynamics ---------------------------------------------------------------------


def taut_accelerations(
    params: CargoParams, q_c: Vec3, dq_c: Vec3, force_enu_n: Vec3
) -> tuple[Vec3, Vec3, float]:
    """Taut-cable accelerations: (T̈_l [m/s²], q̈_c [1/s²], tension [N]).

    `q_c` unit (load → UAV), `dq_c` ⊥ q_c, `force_enu_n` the UAV's thrust vector in ENU plus any
    external force on the UAV other than gravity. The tension may come out negative: then the
    cable cannot stay taut (the caller switches to the slack model)."""
    m_v = params.m_v_kg
    m = params.m_total_kg
    l = params.cable_length_m
    g = params.g_m_s2
    qf = dot3(q_c, force_enu_n)
    w2 = dot3(dq_c, dq_c)
    along = qf + m_v * l * w2  # = (m / m_l) t
    acc_l = (along * q_c[0] / m, along * q_c[1] / m, along * q_c[2] / m - g)
    k = 1.0 / (m_v * l)
    perp = (force_enu_n[0] - qf * q_c[0], force_enu_n[1] - qf * q_c[1], force_enu_n[2] - qf * q_c[2])
    ddq = (k * perp[0] - w2 * q_c[0], k * perp[1] - w2 * q_c[1], k * perp[2] - w2 * q_c[2])
    tension = params.m_l_kg / m * along
    return acc_l, ddq, tension


def taut_uav_acceleration(params: CargoParams, q_c: Vec3, dq_c: Vec3, force_enu_n: Vec3) -> Vec3:
    """T̈_v = T̈_l + l q̈_c for a taut cable."""
    acc_l, ddq, _ = taut_accelerations(params, q_c, dq_c, force_enu_n)
    return add3(acc_l, scale3(params.cable_length_m, ddq))


def slack_accelerations(params: CargoParams, force_enu_n: Vec3, load_on_ground: bool) -> tuple[Vec3, Vec3]:
    """Slack cable (paper eq:av slack, eq:al slack): (T̈_v, T̈_l). The UAV feels its thrust and
    gravity; the load rests (zero) or falls freely (−g e3)."""
    g = params.g_m_s2
    m_v = params.m_v_kg
    acc_v = (force_enu_n[0] / m_v, force_enu_n[1] / m_v, force_enu_n[2] / m_v - g)
    acc_l = (0.0, 0.0, 0.0) if load_on_ground else (0.0, 0.0, -g)
    return acc_v, acc_l


# --- rigid-body dual-quaternion dynamics ---------------------------------------------------------


def body_twist(quat_wxyz: QuatWXYZ, vel_enu_m_s: Vec3, omega_flu_rad_s: Vec3) -> tuple[Vec3, Vec3]:
    """The body twist ξ̂ = ω + v^b ε as (real vector ω, dual vector v^b = Rᵀ Ṫ)."""
    return omega_flu_rad_s, rotate_inverse(quat_wxyz, vel_enu_m_s)


def rigid_body_twist_derivative(
    mass_kg: float,
    inertia_diag_kg_m2: Vec3,
    g_m_s2: float,
    quat_wxyz: QuatWXYZ,
    vel_enu_m_s: Vec3,
    omega_flu_rad_s: Vec3,
    force_enu_n: Vec3,
    torque_flu_nm: Vec3,
) -> tuple[Vec3, Vec3]:
    """ξ̂̇ of a rigid body (paper eq:motion equations = F̂ + û, signs explicit): returns
    (ω̇ = J⁻¹(τ − ω × Jω), v̇^b = Rᵀ(F/m − g e3) − ω × v^b) with F the non-gravity force in ENU."""
    jx, jy, jz = inertia_diag_kg_m2
    w = omega_flu_rad_s
    jw = (jx * w[0], jy * w[1], jz * w[2])
    gyro = cross3(w, jw)
    domega = (
        (torque_flu_nm[0] - gyro[0]) / jx,
        (torque_flu_nm[1] - gyro[1]) / jy,
        (torque_flu_nm[2] - gyro[2]) / jz,
    )
    acc_enu = (force_enu_n[0] / mass_kg, force_enu_n[1] / mass_kg, force_enu_n[2] / mass_kg - g_m_s2)
    vb = rotate_inverse(quat_wxyz, vel_enu_m_s)
    dvb = sub3(rotate_inverse(quat_wxyz, acc_enu), cross3(w, vb))
    return domega, dvb
