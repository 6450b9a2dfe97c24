"""Thrust-vector → attitude extraction, its analytic body-rate feed-forward, and the UAV attitude law.

Pure core, plain floats. Shared by the DQ pose (slack) and load (taut) controllers.

Extraction (paper eq:qvd with NOTES point 3 and any yaw): q_v^d = q_zd ⊗ q_t, where q_zd is the
rotation by the desired yaw ψ about e3 and q_t is the shortest arc from the body z axis b = e3 to
the desired force expressed in the yawed frame, f' = q_zd* ⊗ F_uI ⊗ q_zd. Then
R(q_v^d) e3 = R_z(ψ) f'/|f'| = F_uI/|F_uI| exactly for every ψ (the paper's q_t, built from F_uI
itself, only points the thrust right when ψ = 0). q_t's axis is horizontal, so ψ is the twist
angle of a twist–swing decomposition of q_v^d about e3 (equal to the ZYX yaw when level).

Attitude law (paper eq:drone controller / eq:tau_u, real part of eq:control zero):
  q_e = q_d* ⊗ q, θ_e = rotation vector of q_e (shortest way), ω_d' = R_eᵀ ω_d, ω_e = ω − ω_d',
  τ = J (−k_p θ_e − k_v ω_e − ω × ω_d' + R_eᵀ ω̇_d) + ω × J ω
which is −J(k_p θ_e + k_v ω_e + a_v) with a_v = −J⁻¹ ω × Jω plus the E_{q_e*} ξ_d feed-forward
(its real part d/dt(R_eᵀ ω_d) = R_eᵀ ω̇_d − ω × ω_d'). Closed loop: θ̈_e ≈ −k_p θ_e − k_v θ̇_e.
"""

from __future__ import annotations

import math

from companion.algebra.quaternion import Quaternion
from companion.model.state import QuatWXYZ, Vec3

__all__ = ["attitude_error", "attitude_torque", "body_rates_from_force", "force_command", "force_to_attitude"]

_new = tuple.__new__


def _rotate(q: tuple[float, float, float, float], v: Vec3, inv_norm2: float) -> Vec3:
    """R(q/|q|) v for a quaternion given unnormalised, with 1/|q|² supplied."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy) * inv_norm2
    ty = 2.0 * (z * vx - x * vz) * inv_norm2
    tz = 2.0 * (x * vy - y * vx) * inv_norm2
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def _yaw_quat(yaw_rad: float) -> Quaternion:
    h = 0.5 * yaw_rad
    return _new(Quaternion, (math.cos(h), 0.0, 0.0, math.sin(h)))


def force_to_attitude(force_enu_n: Vec3, yaw_rad: float) -> tuple[Quaternion, Quaternion, Vec3]:
    """(q_v^d, q_t, u): the desired attitude, its swing part and u = f'/|f'| (the desired thrust
    direction in the yawed frame). A zero force gives a level attitude with the desired yaw."""
    c = math.cos(yaw_rad)
    s = math.sin(yaw_rad)
    fx, fy, fz = force_enu_n
    # f' = R_z(ψ)ᵀ F
    px = c * fx + s * fy
    py = -s * fx + c * fy
    n = math.sqrt(px * px + py * py + fz * fz)
    q_z = _yaw_quat(yaw_rad)
    if n < 1e-12:
        return q_z, Quaternion.identity(), (0.0, 0.0, 1.0)
    ux, uy, uz = px / n, py / n, fz / n
    # shortest arc e3 → u: (1 + e3·u, e3 × u) normalised, e3 × u = (−u_y, u_x, 0); 1 + u_z is
    # formed without cancellation when u points down (1 + u_z = (u_x² + u_y²)/(1 − u_z))
    h2 = ux * ux + uy * uy
    w = 1.0 + uz if uz >= 0.0 else h2 / (1.0 - uz)
    k = math.sqrt(w * w + h2)
    if k < 1e-150:
        # thrust straight down: half turn about the yawed x axis
        q_t = _new(Quaternion, (0.0, 1.0, 0.0, 0.0))
    else:
        q_t = _new(Quaternion, (w / k, -uy / k, ux / k, 0.0))
    return q_z * q_t, q_t, (ux, uy, uz)


def body_rates_from_force(
    force_enu_n: Vec3, dforce_enu_n_s: Vec3, yaw_rad: float, yaw_rate_rad_s: float
) -> Vec3:
    """Body angular velocity (FLU) of q_v^d(t) = force_to_attitude(F(t), ψ(t)) given Ḟ and ψ̇.

    Analytic: with u = f'/|f'|, u̇ = (I − u uᵀ) ḟ'/|f'| and ḟ' = R_zᵀ Ḟ − ψ̇ e3 × f', the swing's
    angular velocity (yawed frame) is ω_t = u × u̇ − (u_x u̇_y − u_y u̇_x)/(1 + u_z) u, and the body
    rate is R_tᵀ(ψ̇ e3 + ω_t)."""
    c = math.cos(yaw_rad)
    s = math.sin(yaw_rad)
    fx, fy, fz = force_enu_n
    dfx, dfy, dfz = dforce_enu_n_s
    px = c * fx + s * fy
    py = -s * fx + c * fy
    n = math.sqrt(px * px + py * py + fz * fz)
    if n < 1e-9:
        return (0.0, 0.0, yaw_rate_rad_s)
    # ḟ' = R_zᵀ Ḟ − ψ̇ e3 × f'  (e3 × f' = (−f'_y, f'_x, 0))
    dpx = c * dfx + s * dfy + yaw_rate_rad_s * py
    dpy = -s * dfx + c * dfy - yaw_rate_rad_s * px
    dpz = dfz
    ux, uy, uz = px / n, py / n, fz / n
    r = (ux * dpx + uy * dpy + uz * dpz) / n
    dux, duy, duz = dpx / n - r * ux, dpy / n - r * uy, dpz / n - r * uz
    h2 = ux * ux + uy * uy
    w = 1.0 + uz if uz >= 0.0 else h2 / (1.0 - uz)
    if w < 1e-12:
        twist = 0.0
    else:
        twist = -(ux * duy - uy * dux) / w
    # ω_t = u × u̇ + twist u, plus ψ̇ e3
    wx = uy * duz - uz * duy + twist * ux
    wy = uz * dux - ux * duz + twist * uy
    wz = ux * duy - uy * dux + twist * uz + yaw_rate_rad_s
    # R_tᵀ (ψ̇ e3 + ω_t) with q_t = (1 + u_z, −u_y, u_x, 0)/√(2(1 + u_z)) (see force_to_attitude)
    k2 = w * w + h2
    if k2 < 1e-300:
        return (wx, -wy, -wz)  # half turn about x
    return _rotate((w, uy, -ux, 0.0), (wx, wy, wz), 1.0 / k2)


def attitude_error(quat_wxyz: QuatWXYZ, quat_d: QuatWXYZ) -> tuple[Vec3, Quaternion]:
    """(θ_e, q_e): q_e = q_d* ⊗ q on the w ≥ 0 hemisphere and its rotation vector (body frame)."""
    qd = quat_d if type(quat_d) is Quaternion else _new(Quaternion, tuple(quat_d))
    q = quat_wxyz if type(quat_wxyz) is Quaternion else _new(Quaternion, tuple(quat_wxyz))
    e0, e1, e2, e3 = qd.conj() * q
    if e0 < 0.0:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
    sv = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    f = 2.0 * math.atan2(sv, e0) / sv if sv > 1e-12 else 2.0 / max(e0, 1e-12)
    return (e1 * f, e2 * f, e3 * f), _new(Quaternion, (e0, e1, e2, e3))


def attitude_torque(
    inertia_diag_kg_m2: Vec3,
    quat_wxyz: QuatWXYZ,
    omega_flu_rad_s: Vec3,
    quat_d: QuatWXYZ,
    omega_d_flu_rad_s: Vec3,
    k_p: Vec3,
    k_v: Vec3,
    domega_d_flu_rad_s2: Vec3 = (0.0, 0.0, 0.0),
) -> tuple[Vec3, Vec3]:
    """(τ [N m, FLU], θ_e [rad]) of the attitude law in the module docstring."""
    th, q_e = attitude_error(quat_wxyz, quat_d)
    conj_e = (q_e[0], -q_e[1], -q_e[2], -q_e[3])
    wdx, wdy, wdz = _rotate(conj_e, omega_d_flu_rad_s, 1.0)  # ω_d' = R_eᵀ ω_d
    if domega_d_flu_rad_s2[0] or domega_d_flu_rad_s2[1] or domega_d_flu_rad_s2[2]:
        ax, ay, az = _rotate(conj_e, domega_d_flu_rad_s2, 1.0)
    else:
        ax = ay = az = 0.0
    wx, wy, wz = omega_flu_rad_s
    jx, jy, jz = inertia_diag_kg_m2
    # ω × ω_d'
    cx = wy * wdz - wz * wdy
    cy = wz * wdx - wx * wdz
    cz = wx * wdy - wy * wdx
    # ω × Jω
    gx = wy * jz * wz - wz * jy * wy
    gy = wz * jx * wx - wx * jz * wz
    gz = wx * jy * wy - wy * jx * wx
    tau = (
        jx * (-k_p[0] * th[0] - k_v[0] * (wx - wdx) - cx + ax) + gx,
        jy * (-k_p[1] * th[1] - k_v[1] * (wy - wdy) - cy + ay) + gy,
        jz * (-k_p[2] * th[2] - k_v[2] * (wz - wdz) - cz + az) + gz,
    )
    return tau, th


def force_command(
    inertia_diag_kg_m2: Vec3,
    quat_wxyz: QuatWXYZ,
    omega_flu_rad_s: Vec3,
    force_enu_n: Vec3,
    dforce_enu_n_s: Vec3,
    yaw_rad: float,
    yaw_rate_rad_s: float,
    k_p: Vec3,
    k_v: Vec3,
) -> tuple[QuatWXYZ, float, Vec3, Vec3, Vec3]:
    """(q_d, thrust [N], ω_d [rad/s, FLU], τ [N m, FLU], θ_e [rad]) for a desired UAV force: the
    attitude that points the thrust along it, the thrust F·R(q) e3 along the current body z axis
    (clipped at zero), the rate feed-forward from Ḟ, and the attitude law's torque."""
    q_d, _q_t, _u = force_to_attitude(force_enu_n, yaw_rad)
    w, x, y, z = quat_wxyz
    # body z in ENU: third column of R(q)
    b3x = 2.0 * (x * z + w * y)
    b3y = 2.0 * (y * z - w * x)
    b3z = 1.0 - 2.0 * (x * x + y * y)
    fx, fy, fz = force_enu_n
    thrust = fx * b3x + fy * b3y + fz * b3z
    if thrust < 0.0:
        thrust = 0.0
    rates = body_rates_from_force(force_enu_n, dforce_enu_n_s, yaw_rad, yaw_rate_rad_s)
    tau, th = attitude_torque(inertia_diag_kg_m2, quat_wxyz, omega_flu_rad_s, q_d, rates, k_p, k_v)
    return (q_d[0], q_d[1], q_d[2], q_d[3]), thrust, rates, tau, th
