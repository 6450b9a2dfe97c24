"""Compiled numeric kernels of the control laws, on flat floats: the laws themselves.

Each controller class (dq_load, dq_pose, geometric) and the attitude functions of
companion.control.attitude call these; there is no second Python copy of the formulas (the tests
check them against independent derivations). Derivations: docs/control.md and the docstrings of
the modules that call them. Compiled with numba (`njit(cache=True)`, no fastmath, so every float
operation rounds as in CPython: results are bit-identical to the plain-Python run); with
CARGO_DQ_NO_JIT=1 in the environment the same functions run as plain Python (for debugging).

All kernels live in this one file on purpose: numba's on-disk cache is invalidated by a change of
the caller's source file only, not of a compiled callee in another module. The one outside callee
is the Hamilton product (companion.algebra.quaternion.hamilton_product, compiled here): after
changing it, touch this file.

Constant layouts (float64 arrays built once by the controller):
  DQ load  (24): m, m_v l, g, J(3), k_pl.dual(3), k_vl.dual(3), k_pl.real(3), k_vl.real(3),
                 k_pv.real(3), k_vv.real(3)
  DQ pose  (19): m_v, g, J(3), k_pv.dual(3), k_vv.dual(3), k_pv.real(3), k_vv.real(3)
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import TypeVar, cast

from companion.algebra.quaternion import hamilton_product, quat_from_rotation_matrix

__all__ = ["JIT", "attitude_error_k", "attitude_torque_k", "body_rates_k", "dq_load_k", "dq_pose_k",
           "estimate_k", "force_command_k", "force_to_attitude_k", "geo_load_k", "geo_pose_k",
           "geo_unit_vector_derivatives_k", "lee_attitude_k",
           "unit_vector_derivatives_k"]

_F = TypeVar("_F", bound=Callable[..., object])
_RAD2DEG = 180.0 / math.pi

JIT = False


def _plain(fn: _F) -> _F:
    return fn


_jit: Callable[[_F], _F] = _plain
if not os.environ.get("CARGO_DQ_NO_JIT"):
    try:
        from numba import njit as _njit

        def _compiled(fn: _F) -> _F:
            # no fastmath: no reassociation, no fused multiply-add, IEEE rounding as in CPython
            return cast(_F, _njit(cache=True, fastmath=False)(fn))

        _jit = _compiled
        JIT = True
    except ImportError:  # pragma: no cover - numba is a core dependency
        pass

_qmul = _jit(hamilton_product)

Q4 = tuple[float, float, float, float]
V3 = tuple[float, float, float]


@_jit
def rotate_k(w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float,
             inv_norm2: float) -> V3:
    """R(q/|q|) v for a quaternion given unnormalised, with 1/|q|² supplied."""
    tx = 2.0 * (y * vz - z * vy) * inv_norm2
    ty = 2.0 * (z * vx - x * vz) * inv_norm2
    tz = 2.0 * (x * vy - y * vx) * inv_norm2
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


@_jit
def force_to_attitude_k(fx: float, fy: float, fz: float, yaw_rad: float) -> tuple[float, ...]:
    """(q_v^d(4), q_t(4), u(3)): companion.control.attitude.force_to_attitude."""
    c = math.cos(yaw_rad)
    s = math.sin(yaw_rad)
    # f' = R_z(ψ)ᵀ F
    px = c * fx + s * fy
    py = -s * fx + c * fy
    n = math.sqrt(px * px + py * py + fz * fz)
    h = 0.5 * yaw_rad
    zw = math.cos(h)
    zz = math.sin(h)
    if n < 1e-12:
        return (zw, 0.0, 0.0, zz, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    ux, uy, uz = px / n, py / n, fz / n
    # shortest arc e3 → u: (1 + e3·u, e3 × u) normalised, e3 × u = (−u_y, u_x, 0); 1 + u_z is
    # formed without cancellation when u points down (1 + u_z = (u_x² + u_y²)/(1 − u_z))
    h2 = ux * ux + uy * uy
    w = 1.0 + uz if uz >= 0.0 else h2 / (1.0 - uz)
    k = math.sqrt(w * w + h2)
    if k < 1e-150:
        # thrust straight down: half turn about the yawed x axis
        tw, tx, ty = 0.0, 1.0, 0.0
    else:
        tw, tx, ty = w / k, -uy / k, ux / k
    q0, q1, q2, q3 = _qmul(zw, 0.0, 0.0, zz, tw, tx, ty, 0.0)
    return (q0, q1, q2, q3, tw, tx, ty, 0.0, ux, uy, uz)


@_jit
def body_rates_k(fx: float, fy: float, fz: float, dfx: float, dfy: float, dfz: float,
                 yaw_rad: float, yaw_rate_rad_s: float) -> V3:
    """Body rate of q_v^d(t): companion.control.attitude.body_rates_from_force."""
    c = math.cos(yaw_rad)
    s = math.sin(yaw_rad)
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
    return rotate_k(w, uy, -ux, 0.0, wx, wy, wz, 1.0 / k2)


@_jit
def attitude_error_k(qw: float, qx: float, qy: float, qz: float, dw: float, dx: float, dy: float,
                     dz: float) -> tuple[float, float, float, float, float, float, float]:
    """(θ_e(3), q_e(4)): q_e = q_d* ⊗ q on the w ≥ 0 hemisphere and its rotation vector."""
    e0, e1, e2, e3 = _qmul(dw, -dx, -dy, -dz, qw, qx, qy, qz)
    if e0 < 0.0:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
    sv = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    f = 2.0 * math.atan2(sv, e0) / sv if sv > 1e-12 else 2.0 / max(e0, 1e-12)
    return (e1 * f, e2 * f, e3 * f, e0, e1, e2, e3)


@_jit
def attitude_torque_k(jx: float, jy: float, jz: float, qw: float, qx: float, qy: float, qz: float,
                      wx: float, wy: float, wz: float, dw: float, dx: float, dy: float, dz: float,
                      odx: float, ody: float, odz: float, kpx: float, kpy: float, kpz: float,
                      kvx: float, kvy: float, kvz: float, adx: float, ady: float, adz: float
                      ) -> tuple[float, float, float, float, float, float]:
    """(τ(3), θ_e(3)) of the attitude law (companion.control.attitude module docstring)."""
    t0, t1, t2, e0, e1, e2, e3 = attitude_error_k(qw, qx, qy, qz, dw, dx, dy, dz)
    wdx, wdy, wdz = rotate_k(e0, -e1, -e2, -e3, odx, ody, odz, 1.0)  # ω_d' = R_eᵀ ω_d
    if adx != 0.0 or ady != 0.0 or adz != 0.0:
        ax, ay, az = rotate_k(e0, -e1, -e2, -e3, adx, ady, adz, 1.0)
    else:
        ax = ay = az = 0.0
    # ω × ω_d'
    cx = wy * wdz - wz * wdy
    cy = wz * wdx - wx * wdz
    cz = wx * wdy - wy * wdx
    # ω × Jω
    gx = wy * jz * wz - wz * jy * wy
    gy = wz * jx * wx - wx * jz * wz
    gz = wx * jy * wy - wy * jx * wx
    return (
        jx * (-kpx * t0 - kvx * (wx - wdx) - cx + ax) + gx,
        jy * (-kpy * t1 - kvy * (wy - wdy) - cy + ay) + gy,
        jz * (-kpz * t2 - kvz * (wz - wdz) - cz + az) + gz,
        t0, t1, t2,
    )


@_jit
def force_command_k(jx: float, jy: float, jz: float, qw: float, qx: float, qy: float, qz: float,
                    wx: float, wy: float, wz: float, fx: float, fy: float, fz: float, dfx: float,
                    dfy: float, dfz: float, yaw_rad: float, yaw_rate_rad_s: float, kpx: float,
                    kpy: float, kpz: float, kvx: float, kvy: float, kvz: float
                    ) -> tuple[float, float, float, float, float, float, float, float, float, float,
                               float, float, float, float]:
    """(q_d(4), thrust, ω_d(3), τ(3), θ_e(3)): companion.control.attitude.force_command."""
    a = force_to_attitude_k(fx, fy, fz, yaw_rad)
    d0, d1, d2, d3 = a[0], a[1], a[2], a[3]
    # body z in ENU: third column of R(q)
    b3x = 2.0 * (qx * qz + qw * qy)
    b3y = 2.0 * (qy * qz - qw * qx)
    b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
    thrust = fx * b3x + fy * b3y + fz * b3z
    if thrust < 0.0:
        thrust = 0.0
    rx, ry, rz = body_rates_k(fx, fy, fz, dfx, dfy, dfz, yaw_rad, yaw_rate_rad_s)
    tx, ty, tz, t0, t1, t2 = attitude_torque_k(jx, jy, jz, qw, qx, qy, qz, wx, wy, wz, d0, d1, d2, d3,
                                               rx, ry, rz, kpx, kpy, kpz, kvx, kvy, kvz, 0.0, 0.0, 0.0)
    return (d0, d1, d2, d3, thrust, rx, ry, rz, tx, ty, tz, t0, t1, t2)


@_jit
def unit_vector_derivatives_k(Ax: float, Ay: float, Az: float, dAx: float, dAy: float, dAz: float,
                              ddAx: float, ddAy: float, ddAz: float
                              ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """(u(3), u̇(3), ü(3)) of u = a/|a|: companion.control.dq_load.unit_vector_derivatives."""
    n = math.sqrt(Ax * Ax + Ay * Ay + Az * Az)
    if n < 1e-9:
        n = 1e-9
    ux, uy, uz = Ax / n, Ay / n, Az / n
    dn = ux * dAx + uy * dAy + uz * dAz
    dux, duy, duz = (dAx - dn * ux) / n, (dAy - dn * uy) / n, (dAz - dn * uz) / n
    ddn = dux * dAx + duy * dAy + duz * dAz + ux * ddAx + uy * ddAy + uz * ddAz
    ddux = (ddAx - ddn * ux - 2.0 * dn * dux) / n
    dduy = (ddAy - ddn * uy - 2.0 * dn * duy) / n
    dduz = (ddAz - ddn * uz - 2.0 * dn * duz) / n
    return (ux, uy, uz, dux, duy, duz, ddux, dduy, dduz)


@_jit
def dq_load_k(c, qx: float, qy: float, qz: float, dqx: float, dqy: float, dqz: float,  # type: ignore[no-untyped-def]
              plx: float, ply: float, plz: float, vlx: float, vly: float, vlz: float,
              qw_: float, qx_: float, qy_: float, qz_: float, wx: float, wy: float, wz: float,
              pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
              adx: float, ady: float, adz: float, jdx: float, jdy: float, jdz: float,
              sdx: float, sdy: float, sdz: float, yaw_rad: float, yaw_rate_rad_s: float,
              aox: float, aoy: float, aoz: float, jox: float, joy: float, joz: float,
              sox: float, soy: float, soz: float, ffx: float, ffy: float, ffz: float):
    """The DQ load law (companion.control.dq_load) for the measured cable q_c, q̇_c, load
    position/velocity, UAV attitude/rate, the load reference, offsets added to its acceleration,
    jerk and snap (integral action) and the force feed-forward; `c` the DQ-load constants (module
    docstring). Returns (q_d(4), thrust, ω_d(3), τ(3), then the debug values: |e_load|,
    cable-direction error [deg], swing [deg], |θ_e| [deg], q_c^d(3), F(3))."""
    adx, ady, adz = adx + aox, ady + aoy, adz + aoz
    jdx, jdy, jdz = jdx + jox, jdy + joy, jdz + joz
    sdx, sdy, sdz = sdx + sox, sdy + soy, sdz + soz
    m, mvl, g = c[0], c[1], c[2]
    kpd0, kpd1, kpd2 = c[6], c[7], c[8]
    kvd0, kvd1, kvd2 = c[9], c[10], c[11]
    kpr0, kpr1, kpr2 = c[12], c[13], c[14]
    kvr0, kvr1, kvr2 = c[15], c[16], c[17]

    # --- load position loop (dual part) -------------------------------------------------
    ex, ey, ez = plx - pdx, ply - pdy, plz - pdz
    vx, vy, vz = vlx - vdx, vly - vdy, vlz - vdz
    e2x = -kpd0 * ex - kvd0 * vx
    e2y = -kpd1 * ey - kvd1 * vy
    e2z = -kpd2 * ez - kvd2 * vz
    Ax, Ay, Az = adx + e2x, ady + e2y, adz + e2z + g
    # error acceleration the along-cable force realises at the MEASURED cable direction
    # (taut model: T̈_l = (q_c·A) q_c − g e3); equals the designed one when q_c = q_c^d
    qA = qx * Ax + qy * Ay + qz * Az
    r2x, r2y, r2z = qA * qx - adx, qA * qy - ady, qA * qz - g - adz
    e3x = -kpd0 * vx - kvd0 * r2x
    e3y = -kpd1 * vy - kvd1 * r2y
    e3z = -kpd2 * vz - kvd2 * r2z
    e4x = -kpd0 * r2x - kvd0 * e3x
    e4y = -kpd1 * r2y - kvd1 * e3y
    e4z = -kpd2 * r2z - kvd2 * e3z
    dAx, dAy, dAz = jdx + e3x, jdy + e3y, jdz + e3z
    ddAx, ddAy, ddAz = sdx + e4x, sdy + e4y, sdz + e4z

    # --- desired cable direction and its analytic derivatives --------------------------
    ux, uy, uz, dux, duy, duz, ddux, dduy, dduz = unit_vector_derivatives_k(
        Ax, Ay, Az, dAx, dAy, dAz, ddAx, ddAy, ddAz)
    # ω_d = q_cd × q̇_cd, ω̇_d = q_cd × q̈_cd
    wdx, wdy, wdz = uy * duz - uz * duy, uz * dux - ux * duz, ux * duy - uy * dux
    awx, awy, awz = uy * dduz - uz * dduy, uz * ddux - ux * dduz, ux * dduy - uy * ddux

    # --- cable-direction errors (real part) ----------------------------------------------
    qu = qx * ux + qy * uy + qz * uz
    cex, cey, cez = qu * qx - ux, qu * qy - uy, qu * qz - uz  # q × (q × q_cd)
    # q̇_ce = q̇ − ω_d × q
    dcex = dqx - (wdy * qz - wdz * qy)
    dcey = dqy - (wdz * qx - wdx * qz)
    dcez = dqz - (wdx * qy - wdy * qx)
    # desired tangential acceleration before projection
    tx = (awy * qz - awz * qy) + (wdy * dqz - wdz * dqy) - kpr0 * cex - kvr0 * dcex
    ty = (awz * qx - awx * qz) + (wdz * dqx - wdx * dqz) - kpr1 * cey - kvr1 * dcey
    tz = (awx * qy - awy * qx) + (wdx * dqy - wdy * dqx) - kpr2 * cez - kvr2 * dcez
    tq = tx * qx + ty * qy + tz * qz
    # --- force split ----------------------------------------------------------------------
    w2 = dqx * dqx + dqy * dqy + dqz * dqz
    f_par = m * qA - mvl * w2
    Fx = f_par * qx + mvl * (tx - tq * qx)
    Fy = f_par * qy + mvl * (ty - tq * qy)
    Fz = f_par * qz + mvl * (tz - tq * qz)
    Fx, Fy, Fz = Fx + ffx, Fy + ffy, Fz + ffz

    # --- attitude, thrust, rates, torque ----------------------------------------------------
    # Ḟ ≈ m Ȧ: the along-cable part's rate; the cable loop's own rate is left to feedback
    o = force_command_k(c[3], c[4], c[5], qw_, qx_, qy_, qz_, wx, wy, wz, Fx, Fy, Fz,
                        m * dAx, m * dAy, m * dAz, yaw_rad, yaw_rate_rad_s,
                        c[18], c[19], c[20], c[21], c[22], c[23])
    t0, t1, t2 = o[11], o[12], o[13]
    cos_err = max(-1.0, min(1.0, qu))
    return (o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], o[10],
            math.sqrt(ex * ex + ey * ey + ez * ez),
            math.acos(cos_err) * _RAD2DEG,
            math.acos(max(-1.0, min(1.0, qz))) * _RAD2DEG,
            math.sqrt(t0 * t0 + t1 * t1 + t2 * t2) * _RAD2DEG,
            ux, uy, uz, Fx, Fy, Fz)


@_jit
def dq_pose_k(c, px: float, py: float, pz: float, vx_: float, vy_: float, vz_: float,  # type: ignore[no-untyped-def]
              w: float, x: float, y: float, z: float, wx: float, wy: float, wz: float,
              pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
              adx: float, ady: float, adz: float, jdx: float, jdy: float, jdz: float,
              yaw_rad: float, yaw_rate_rad_s: float, aox: float, aoy: float, aoz: float,
              jox: float, joy: float, joz: float):
    """The DQ pose law (companion.control.dq_pose) for the UAV's pose and twist, a UAV reference
    and offsets added to its acceleration and jerk (integral action); `c` the DQ-pose constants
    (module docstring). Returns (q_d(4), thrust, ω_d(3), τ(3), then the debug values: |e_pos|,
    |e_vel|, |θ_e| [deg], F(3))."""
    adx, ady, adz = adx + aox, ady + aoy, adz + aoz
    jdx, jdy, jdz = jdx + jox, jdy + joy, jdz + joz
    mv, g = c[0], c[1]
    kp0, kp1, kp2 = c[5], c[6], c[7]
    kv0, kv1, kv2 = c[8], c[9], c[10]
    ex, ey, ez = px - pdx, py - pdy, pz - pdz
    vx, vy, vz = vx_ - vdx, vy_ - vdy, vz_ - vdz
    tex, tey, tez = rotate_k(w, -x, -y, -z, ex, ey, ez, 1.0)  # Rᵀ e
    sex, sey, sez = rotate_k(w, -x, -y, -z, vx, vy, vz, 1.0)
    # body-frame commanded change of the dual twist + cancellation of ω × v^b (−F̂ term)
    bx = (wy * sez - wz * sey) - kp0 * tex - kv0 * sex
    by = (wz * sex - wx * sez) - kp1 * tey - kv1 * sey
    bz = (wx * sey - wy * sex) - kp2 * tez - kv2 * sez
    cx, cy, cz = rotate_k(w, x, y, z, bx, by, bz, 1.0)
    Fx = mv * (adx + cx)
    Fy = mv * (ady + cy)
    Fz = mv * (adz + cz + g)
    # analytic Ḟ for the rate feed-forward (designed error dynamics, inertial axes)
    e2x, e2y, e2z = -kp0 * ex - kv0 * vx, -kp1 * ey - kv1 * vy, -kp2 * ez - kv2 * vz
    o = force_command_k(c[2], c[3], c[4], w, x, y, z, wx, wy, wz, Fx, Fy, Fz,
                        mv * (jdx - kp0 * vx - kv0 * e2x),
                        mv * (jdy - kp1 * vy - kv1 * e2y),
                        mv * (jdz - kp2 * vz - kv2 * e2z),
                        yaw_rad, yaw_rate_rad_s, c[11], c[12], c[13], c[14], c[15], c[16])
    t0, t1, t2 = o[11], o[12], o[13]
    return (o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], o[10],
            math.sqrt(ex * ex + ey * ey + ez * ez),
            math.sqrt(vx * vx + vy * vy + vz * vz),
            math.sqrt(t0 * t0 + t1 * t1 + t2 * t2) * _RAD2DEG,
            Fx, Fy, Fz)


@_jit
def _clip(x: float, c: float) -> float:
    return c if x > c else (-c if x < -c else x)


@_jit
def estimate_k(t_s: float, t_last_s: float, has_t_last: bool, px: float, py: float, pz: float,
               rpx: float, rpy: float, rpz: float, vx: float, vy: float, rvx: float, rvy: float,
               mom_x: float, mom_y: float, sigma: float, fx: float, fy: float, mhx: float, mhy: float,
               has_mom_hat: bool, fcx: float, fcy: float, at_uav: bool, observer_rad_s: float,
               clip_m: float, max_thrust_frac: float, max_horizontal_m_s2: float, m: float, g: float,
               ki0: float, ki1: float, ki2: float) -> tuple[float, ...]:
    """One step of the integral action / momentum observer of companion.control.estimation for
    the tracked body's position/velocity and its reference, the horizontal momentum, the estimate
    (σ, f_xy), the observer state p̂ and the last commanded horizontal thrust. Returns (σ, f_x,
    f_y, p̂_x, p̂_y, p̂ set (0/1), and the reference offsets a_x, a_y, j_x, j_y, s_x, s_y)."""
    ex, ey, ez = px - rpx, py - rpy, pz - rpz
    e0, e1, e2 = _clip(ex, clip_m), _clip(ey, clip_m), _clip(ez, clip_m)
    in0, in1 = abs(ex) < clip_m, abs(ey) < clip_m
    de0, de1 = vx - rvx, vy - rvy
    dt = 0.0 if not has_t_last else max(0.0, t_s - t_last_s)
    if dt > 0.0:  # explicit Euler at the control rate, then clamp (anti-windup)
        sigma = _clip(sigma - dt * ki2 * e2 / g, max_thrust_frac)
        lim_f = max_horizontal_m_s2 * m
        if observer_rad_s > 0.0:
            if not has_mom_hat:
                mhx, mhy = mom_x, mom_y
                has_mom_hat = True
            else:
                # p̂̇ = F + d̂, d̂ = L (p − p̂): d̂̇ = L (d − d̂); compensation f = −d̂
                dhx, dhy = -fx, -fy
                mhx, mhy = mhx + dt * (fcx + dhx), mhy + dt * (fcy + dhy)
                fx = _clip(-observer_rad_s * (mom_x - mhx), lim_f)
                fy = _clip(-observer_rad_s * (mom_y - mhy), lim_f)
        else:
            fx = _clip(fx - dt * ki0 * m * e0, lim_f)
            fy = _clip(fy - dt * ki1 * m * e1, lim_f)
    aox, aoy = (0.0, 0.0) if at_uav else (fx / m, fy / m)
    if observer_rad_s > 0.0:  # a filtered estimate: its rate is not fed forward
        jox = joy = sox = soy = 0.0
    else:
        jox, joy = -ki0 * e0, -ki1 * e1
        sox = -ki0 * de0 if in0 else 0.0
        soy = -ki1 * de1 if in1 else 0.0
    return (sigma, fx, fy, mhx, mhy, 1.0 if has_mom_hat else 0.0, aox, aoy, jox, joy, sox, soy)


# --- the geometric baseline (companion.control.geometric), on 3-tuples --------------------------
# The helpers keep the Python law's association order (a + b + c left to right, −k1 e1 − k2 e2),
# so the compiled law rounds exactly as the plain one did.


@_jit
def _add(a: V3, b: V3) -> V3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@_jit
def _add3(a: V3, b: V3, c: V3) -> V3:
    return (a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2])


@_jit
def _add4(a: V3, b: V3, c: V3, d: V3) -> V3:
    return (a[0] + b[0] + c[0] + d[0], a[1] + b[1] + c[1] + d[1], a[2] + b[2] + c[2] + d[2])


@_jit
def _sub(a: V3, b: V3) -> V3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@_jit
def _sc(s: float, a: V3) -> V3:
    return (s * a[0], s * a[1], s * a[2])


@_jit
def _dot(a: V3, b: V3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jit
def _cross(a: V3, b: V3) -> V3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@_jit
def _norm(a: V3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@_jit
def _pd(k1: V3, e1: V3, k2: V3, e2: V3) -> V3:
    """−k1 e1 − k2 e2 (per axis)."""
    return (-k1[0] * e1[0] - k2[0] * e2[0], -k1[1] * e1[1] - k2[1] * e2[1], -k1[2] * e1[2] - k2[2] * e2[2])


_quat_from_matrix = _jit(quat_from_rotation_matrix)


@_jit
def geo_unit_vector_derivatives_k(v: V3, dv: V3, d2v: V3, d3v: V3) -> tuple[V3, V3, V3, V3]:
    """u = v/|v| and its first three derivatives: companion.control.geometric.unit_vector_derivatives."""
    n = _norm(v)
    if n < 1e-9:  # undefined direction (a free-fall reference): no feed-forward
        return (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    u = _sc(1.0 / n, v)
    n1 = _dot(u, dv)
    n2 = (_dot(dv, dv) + _dot(v, d2v) - n1 * n1) / n
    n3 = (3.0 * _dot(dv, d2v) + _dot(v, d3v) - 3.0 * n1 * n2) / n
    u1 = _sc(1.0 / n, _add(dv, _sc(-n1, u)))
    u2 = _sc(1.0 / n, _add3(d2v, _sc(-n2, u), _sc(-2.0 * n1, u1)))
    u3 = _sc(1.0 / n, _add4(d3v, _sc(-n3, u), _sc(-3.0 * n2, u1), _sc(-3.0 * n1, u2)))
    return u, u1, u2, u3


@_jit
def _rotation_from_force(F: V3, dF: V3, yaw: float, yaw_rate: float, b1_now: V3
                         ) -> tuple[V3, V3, V3, V3]:
    """(b1, b2, b3 of R_c, Ω_c body) from the force, its rate, the yaw and its rate."""
    n = _norm(F)
    if n < 1e-9:
        b3, db3 = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
    else:
        b3 = _sc(1.0 / n, F)
        db3 = _sc(1.0 / n, _add(dF, _sc(-_dot(b3, dF), b3)))
    c, s = math.cos(yaw), math.sin(yaw)
    b1d = (c, s, 0.0)
    db1d = (-s * yaw_rate, c * yaw_rate, 0.0)
    C = _cross(b3, b1d)
    nc = _norm(C)
    if nc < 1e-6:
        # thrust along the heading: keep the current b1 projected (no rate feed-forward)
        b2 = _cross(b3, b1_now)
        b2 = _sc(1.0 / max(_norm(b2), 1e-12), b2)
        return _cross(b2, b3), b2, b3, (0.0, 0.0, 0.0)
    dC = _add(_cross(db3, b1d), _cross(b3, db1d))
    b2 = _sc(1.0 / nc, C)
    db2 = _sc(1.0 / nc, _add(dC, _sc(-_dot(b2, dC), b2)))
    b1 = _cross(b2, b3)
    db1 = _add(_cross(db2, b3), _cross(b2, db3))
    # Ω^ = R_cᵀ Ṙ_c: Ω_x = b3·ḃ2, Ω_y = b1·ḃ3, Ω_z = b2·ḃ1
    return b1, b2, b3, (_dot(b3, db2), _dot(b1, db3), _dot(b2, db1))


@_jit
def lee_attitude_k(F: V3, dF: V3, yaw: float, yaw_rate: float, q: Q4, Om: V3, J: V3, k_R: V3,
                   k_Om: V3) -> tuple[Q4, float, V3, V3, float]:
    """Lee 2010 attitude law: (q_c, thrust F·R e3, Ω_c, M, |e_R|) (companion.control.geometric)."""
    w, x, y, z = q
    # columns r1, r2, r3 of R (body axes in ENU)
    r0 = (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y))
    r1 = (2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x))
    r2 = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    c0, c1, c2, Om_c = _rotation_from_force(F, dF, yaw, yaw_rate, r0)
    # RᵀR_c[i][j] = r_i · c_j
    m0 = (_dot(r0, c0), _dot(r0, c1), _dot(r0, c2))
    m1 = (_dot(r1, c0), _dot(r1, c1), _dot(r1, c2))
    m2 = (_dot(r2, c0), _dot(r2, c1), _dot(r2, c2))
    # e_R = ½ (R_cᵀR − RᵀR_c)^∨ with (R_cᵀR) = (RᵀR_c)ᵀ: vee of the antisymmetric part of −RᵀR_c
    e_R = (0.5 * (m1[2] - m2[1]), 0.5 * (m2[0] - m0[2]), 0.5 * (m0[1] - m1[0]))
    Om_d = (_dot(m0, Om_c), _dot(m1, Om_c), _dot(m2, Om_c))  # RᵀR_c Ω_c
    e_Om = (Om[0] - Om_d[0], Om[1] - Om_d[1], Om[2] - Om_d[2])
    JOm = (J[0] * Om[0], J[1] * Om[1], J[2] * Om[2])
    gyro = _cross(Om, JOm)
    hat = _cross(Om, Om_d)  # Ω̂ RᵀR_c Ω_c   (Ω̇_c = 0)
    M = (
        -k_R[0] * e_R[0] - k_Om[0] * e_Om[0] + gyro[0] - J[0] * hat[0],
        -k_R[1] * e_R[1] - k_Om[1] * e_Om[1] + gyro[1] - J[1] * hat[1],
        -k_R[2] * e_R[2] - k_Om[2] * e_Om[2] + gyro[2] - J[2] * hat[2],
    )
    thrust = max(0.0, _dot(F, r2))
    qc = _quat_from_matrix(c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2])
    return qc, thrust, Om_c, M, _norm(e_R)


@_jit
def geo_pose_k(c, p: V3, v: V3, q: Q4, Om: V3, pd: V3, vd: V3, a: V3, j: V3,  # type: ignore[no-untyped-def]
               yaw: float, yaw_rate: float, a_off: V3, j_off: V3):
    """Lee 2010 SE(3) tracking of the UAV alone (companion.control.geometric.GeometricPoseController);
    `c` its constants (m_v, g, J(3), k_x_uav(3), k_v_uav(3), k_R(3), k_Omega(3)). Returns (q_c, thrust,
    Ω_c, M, |e_x|, |e_R|)."""
    a, j = _add(a, a_off), _add(j, j_off)
    mv, grav = c[0], c[1]
    J = (c[2], c[3], c[4])
    e_x = _sub(p, pd)
    e_v = _sub(v, vd)
    F = _add(_pd((c[5], c[6], c[7]), e_x, (c[8], c[9], c[10]), e_v),
             (mv * a[0], mv * a[1], mv * (a[2] + grav)))
    dF = _sc(mv, j)
    qc, thrust, Om_c, M, eR = lee_attitude_k(F, dF, yaw, yaw_rate, q, Om, J, (c[11], c[12], c[13]),
                                             (c[14], c[15], c[16]))
    return qc, thrust, Om_c, M, _norm(e_x), eR


@_jit
def geo_load_k(c, flat: bool, commanded: bool, xq: V3, vq: V3, q: Q4, Om: V3, xl: V3, vl: V3,  # type: ignore[no-untyped-def]
               pd: V3, vd: V3, a: V3, jerk: V3, snap: V3, yaw: float, yaw_rate: float, a_off: V3,
               j_off: V3, s_off: V3, force_ff: V3):
    """Sreenath 2013 load law (companion.control.geometric.GeometricLoadController); `c` its constants
    (m_v, m, l, g, J(3), k_x(3), k_v(3), k_q(3), k_w(3), k_R(3), k_Omega(3)), `flat` the cable_ff
    "flat" option, `commanded` the feedforward "commanded" option. Returns (q_c, thrust, Ω_c, M,
    |e_x|, cable error [rad], |e_R|, p_c, F)."""
    a, jerk, snap = _add(a, a_off), _add(jerk, j_off), _add(snap, s_off)
    mv, m, l, grav = c[0], c[1], c[2], c[3]
    J = (c[4], c[5], c[6])
    kx, kv = (c[7], c[8], c[9]), (c[10], c[11], c[12])
    d = _sub(xq, xl)
    nd = _norm(d)
    p = _sc(1.0 / nd, d) if nd > 1e-9 else (0.0, 0.0, 1.0)
    # ṗ from the velocities, projected on the tangent plane (exact for a taut cable)
    dv = _sub(vq, vl)
    pdot = _sc(1.0 / l, _add(dv, _sc(-_dot(dv, p), p)))
    e_x = _sub(xl, pd)
    e_v = _sub(vl, vd)
    A = _add3(_pd(kx, e_x, kv, e_v), (m * a[0], m * a[1], m * (a[2] + grav)),
              _sc(-mv * l * _dot(pdot, pdot), p))
    nA = _norm(A)
    p_cmd = _sc(1.0 / nA, A) if nA > 1e-9 else p
    F_n = _sc(_dot(A, p), p)
    # flat-reference cable direction and its derivatives (analytic, from acc, jerk, snap)
    p_f, dp_f, d2p_f, d3p_f = geo_unit_vector_derivatives_k((a[0], a[1], a[2] + grav), jerk, snap,
                                                            (0.0, 0.0, 0.0))
    dA = (0.0, 0.0, 0.0)
    if flat or nA <= 1e-9:
        p_d, dp_d, d2p_d = p_f, dp_f, d2p_f
    else:
        # derivatives of p_cmd = A/|A| itself (companion.control.geometric.update)
        if commanded:
            acc_l = _add(_sc((_dot(A, p) + mv * l * _dot(pdot, pdot)) / m, p), (0.0, 0.0, -grav))
        else:
            acc_l = _add(_sc(_dot(A, p) / m, p), (0.0, 0.0, -grav))
        e_a = _sub(acc_l, a)
        dA = _add(_pd(kx, e_v, kv, e_a), _sc(m, jerk))
        if commanded:
            e_j = _sub(_sc(1.0 / m, dA), jerk)
        else:
            jerk_l = _sc(1.0 / m, _add(_sc(_dot(dA, p) + _dot(A, pdot), p), _sc(_dot(A, p), pdot)))
            e_j = _sub(jerk_l, jerk)
        d2A = _add(_pd(kx, e_a, kv, e_j), _sc(m, snap))
        p_d, dp_d, d2p_d, _u3 = geo_unit_vector_derivatives_k(A, dA, d2A, (0.0, 0.0, 0.0))
    w_d = _cross(p_d, dp_d)
    e_p = _cross(p, _cross(p, p_cmd))
    e_pd = _sub(pdot, _cross(w_d, p))
    F_pd = _pd((c[13], c[14], c[15]), e_p, (c[16], c[17], c[18]), e_pd)
    F_ff = _add(_sc(mv * l * _dot(p, w_d), _cross(p, pdot)), _sc(mv * l, _cross(_cross(p_d, d2p_d), p)))
    F = _add4(F_n, F_pd, F_ff, force_ff)
    if commanded and not flat and nA > 1e-9:
        dF = dA  # the rate of the commanded along-cable force, feedback included (Ḟ ≈ Ȧ)
    else:
        dF = _add(_sc(m, jerk), _sc(mv * l, d3p_f))  # nominal: F_nom = m(ẍ_d + g e3) + m_v l p̈_d
    qc, thrust, Om_c, M, eR = lee_attitude_k(F, dF, yaw, yaw_rate, q, Om, J, (c[19], c[20], c[21]),
                                             (c[22], c[23], c[24]))
    cable_err = math.acos(max(-1.0, min(1.0, _dot(p, p_cmd))))
    return qc, thrust, Om_c, M, _norm(e_x), cable_err, eR, p_cmd, F
