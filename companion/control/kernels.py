"""Compiled numeric kernels of the DQ laws, the attitude chain and the integral action, on flat
floats: the laws themselves (the geometric baseline's are in companion.control.geometric_kernels).

The controller classes (dq_load, dq_pose, estimation) and the attitude functions of
companion.control.attitude call these; there is no second Python copy of the formulas (the tests
check them against independent derivations). Derivations: docs/control.md and the docstrings of
the modules that call them. Compiled by companion.jit (numba, cache=True,
no fastmath: results bit-identical to the plain-Python run).

A kernel calls only kernels of its own file on purpose: numba's on-disk cache is invalidated by a
change of the caller's source file only, not of a compiled callee in another module. The outside
callees are the Hamilton product (companion.algebra.quaternion.hamilton_product), the cable
state (companion.model.cargo.cable_state_flat), compiled here, and the integral action's kernels
(companion.control.estimation_kernels): after changing any of them, touch this file.

Constant layouts (float64 arrays built once by the controller):
  DQ load  (24): m, m_v l, g, J(3), k_pl.dual(3), k_vl.dual(3), k_pl.real(3), k_vl.real(3),
                 k_pv.real(3), k_vv.real(3)
  DQ pose  (19): m_v, g, J(3), k_pv.dual(3), k_vv.dual(3), k_pv.real(3), k_vv.real(3)
A law under integral action runs as one call (`dq_load_est_k`, `dq_pose_est_k`; the geometric
ones in geometric_kernels): the estimate's step (companion.control.estimation_kernels), the law
with its offsets, the thrust scale.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.algebra.quaternion import hamilton_product
from companion.control.estimation_kernels import State, estimate_k, estimate_thrust_k
from companion.jit import JIT, jit
from companion.model.cargo import cable_state_flat

__all__ = ["attitude_error_k", "attitude_torque_k", "body_rates_k", "dq_load_est_k", "dq_load_k",
           "dq_pose_est_k", "dq_pose_k", "force_command_k", "force_to_attitude_k",
           "unit_vector_derivatives_k", "warm_up"]

_RAD2DEG = 180.0 / math.pi

_qmul = jit(hamilton_product)
_cable = jit(cable_state_flat)

Q4 = tuple[float, float, float, float]
V3 = tuple[float, float, float]
Consts = npt.NDArray[np.float64]  # a law's constants (layouts above)


@jit
def rotate_k(w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float,
             inv_norm2: float) -> V3:
    """R(q/|q|) v for a quaternion given unnormalised, with 1/|q|² supplied."""
    tx = 2.0 * (y * vz - z * vy) * inv_norm2
    ty = 2.0 * (z * vx - x * vz) * inv_norm2
    tz = 2.0 * (x * vy - y * vx) * inv_norm2
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


@jit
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


@jit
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


@jit
def attitude_error_k(qw: float, qx: float, qy: float, qz: float, dw: float, dx: float, dy: float,
                     dz: float) -> tuple[float, float, float, float, float, float, float]:
    """(θ_e(3), q_e(4)): q_e = q_d* ⊗ q on the w ≥ 0 hemisphere and its rotation vector."""
    e0, e1, e2, e3 = _qmul(dw, -dx, -dy, -dz, qw, qx, qy, qz)
    if e0 < 0.0:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
    sv = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    f = 2.0 * math.atan2(sv, e0) / sv if sv > 1e-12 else 2.0 / max(e0, 1e-12)
    return (e1 * f, e2 * f, e3 * f, e0, e1, e2, e3)


@jit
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


@jit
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


@jit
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


@jit
def dq_load_k(c: Consts, pux: float, puy: float, puz: float, vux: float, vuy: float, vuz: float,
              plx: float, ply: float, plz: float, vlx: float, vly: float, vlz: float,
              qw_: float, qx_: float, qy_: float, qz_: float, wx: float, wy: float, wz: float,
              pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
              adx: float, ady: float, adz: float, jdx: float, jdy: float, jdz: float,
              sdx: float, sdy: float, sdz: float, yaw_rad: float, yaw_rate_rad_s: float,
              aox: float, aoy: float, aoz: float, jox: float, joy: float, joz: float,
              sox: float, soy: float, soz: float, ffx: float, ffy: float, ffz: float
              ) -> tuple[float, ...]:
    """The DQ load law (companion.control.dq_load) for the measured UAV and load positions and
    velocities (cable q_c, q̇_c from model.cargo.cable_state_flat), UAV attitude/rate, the load
    reference, offsets added to its acceleration, jerk and snap (integral action) and the force
    feed-forward; `c` the DQ-load constants (module docstring). Returns (q_d(4), thrust, ω_d(3),
    τ(3), then the debug values: |e_load|, cable-direction error [deg], swing [deg], |θ_e| [deg],
    q_c^d(3), F(3))."""
    adx, ady, adz = adx + aox, ady + aoy, adz + aoz
    jdx, jdy, jdz = jdx + jox, jdy + joy, jdz + joz
    sdx, sdy, sdz = sdx + sox, sdy + soy, sdz + soz
    qx, qy, qz, dqx, dqy, dqz, _dist = _cable(pux, puy, puz, vux, vuy, vuz, plx, ply, plz, vlx, vly, vlz)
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


@jit
def dq_pose_k(c: Consts, px: float, py: float, pz: float, vx_: float, vy_: float, vz_: float,
              w: float, x: float, y: float, z: float, wx: float, wy: float, wz: float,
              pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
              adx: float, ady: float, adz: float, jdx: float, jdy: float, jdz: float,
              yaw_rad: float, yaw_rate_rad_s: float, aox: float, aoy: float, aoz: float,
              jox: float, joy: float, joz: float) -> tuple[float, ...]:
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


@jit
def dq_load_est_k(c: Consts, ce: Consts, shared: State, own: State, at_uav: bool, t_s: float,
                  tpx: float, tpy: float, tpz: float, tvx: float, tvy: float, tvz: float,
                  pux: float, puy: float, puz: float, vux: float, vuy: float, vuz: float,
                  plx: float, ply: float, plz: float, vlx: float, vly: float, vlz: float,
                  qw: float, qx: float, qy: float, qz: float, wx: float, wy: float, wz: float,
                  pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
                  adx: float, ady: float, adz: float, jdx: float, jdy: float, jdz: float,
                  sdx: float, sdy: float, sdz: float, yaw_rad: float, yaw_rate_rad_s: float
                  ) -> tuple[float, ...]:
    """One control step of the DQ load law under integral action, in one call: `estimate_k` for
    the load and the tracked reference position/velocity tp, tv, the law for its reference pd …
    with the estimate's offsets (and, `at_uav`, the horizontal estimate cancelled in the UAV
    force), `estimate_thrust_k`. Returns dq_load_k's values with the thrust scaled, then σ, f_x,
    f_y."""
    sigma, fx, fy, aox, aoy, jox, joy, sox, soy = estimate_k(
        ce, shared, own, t_s, False, at_uav, plx, ply, plz, tpx, tpy, tpz, vlx, vly, tvx, tvy, vux, vuy, vlx,
        vly)
    ffx, ffy = (fx, fy) if at_uav else (0.0, 0.0)
    o = dq_load_k(c, pux, puy, puz, vux, vuy, vuz, plx, ply, plz, vlx, vly, vlz, qw, qx, qy, qz, wx, wy, wz,
                  pdx, pdy, pdz, vdx, vdy, vdz, adx, ady, adz, jdx, jdy, jdz, sdx, sdy, sdz, yaw_rad,
                  yaw_rate_rad_s, aox, aoy, 0.0, jox, joy, 0.0, sox, soy, 0.0, ffx, ffy, 0.0)
    thrust = estimate_thrust_k(own, sigma, o[4], qw, qx, qy, qz)
    return (o[0], o[1], o[2], o[3], thrust, o[5], o[6], o[7], o[8], o[9], o[10], o[11], o[12], o[13],
            o[14], o[15], o[16], o[17], o[18], o[19], o[20], sigma, fx, fy)


@jit
def dq_pose_est_k(c: Consts, ce: Consts, shared: State, own: State, t_s: float, tpx: float,
                  tpy: float, tpz: float, tvx: float, tvy: float, tvz: float, px: float, py: float,
                  pz: float, vx: float, vy: float, vz: float, w: float, x: float, y: float, z: float,
                  wx: float, wy: float, wz: float, pdx: float, pdy: float, pdz: float, vdx: float,
                  vdy: float, vdz: float, adx: float, ady: float, adz: float, jdx: float, jdy: float,
                  jdz: float, yaw_rad: float, yaw_rate_rad_s: float) -> tuple[float, ...]:
    """One control step of the DQ pose law under integral action (a UAV reference), in one call:
    `estimate_k` for the UAV and the tracked reference position/velocity tp, tv, the law for its
    reference pd … with the estimate's offsets, `estimate_thrust_k`. Returns dq_pose_k's values
    with the thrust scaled, then σ, f_x, f_y."""
    sigma, fx, fy, aox, aoy, jox, joy, _sox, _soy = estimate_k(
        ce, shared, own, t_s, True, False, px, py, pz, tpx, tpy, tpz, vx, vy, tvx, tvy, vx, vy, 0.0, 0.0)
    o = dq_pose_k(c, px, py, pz, vx, vy, vz, w, x, y, z, wx, wy, wz, pdx, pdy, pdz, vdx, vdy, vdz,
                  adx, ady, adz, jdx, jdy, jdz, yaw_rad, yaw_rate_rad_s, aox, aoy, 0.0, jox, joy, 0.0)
    thrust = estimate_thrust_k(own, sigma, o[4], w, x, y, z)
    return (o[0], o[1], o[2], o[3], thrust, o[5], o[6], o[7], o[8], o[9], o[10], o[11], o[12], o[13],
            o[14], o[15], o[16], sigma, fx, fy)


_warmed = False


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) every law's kernel, once per process: the
    first call of a kernel otherwise costs its compilation (seconds) or its cache load (ms) inside
    the control loop. companion.flight.step.build_machine calls it, so a flight has its kernels
    ready before it arms. The argument types are those the controller classes pass (floats,
    Python bools, 1-D float64 arrays); tests/test_control_kernels.py checks that a flight's calls
    then compile nothing new."""
    global _warmed
    if _warmed or not JIT:
        return
    from companion.control.geometric_kernels import (
        geo_load_est_k,
        geo_load_flat_k,
        geo_load_k,
        geo_pose_est_k,
        geo_pose_flat_k,
        geo_pose_k,
    )

    z3 = (0.0, 0.0, 0.0)
    q1 = (1.0, 0.0, 0.0, 0.0)
    up = (0.0, 0.0, 1.0)
    ce = np.array((2.0, 0.05, 0.6, 1.0, 1.0, 0.9, 9.81, 0.1, 0.1, 0.1))
    shared, own = np.zeros(3), np.zeros(7)
    uav = (*up, *z3, *q1, *z3)  # pose, velocity, attitude, rate
    cargo = (*up, *z3, *z3, *z3, *q1, *z3)  # UAV and load positions and velocities, attitude, rate
    ref_uav = (*z3, *z3, *z3, *z3, 0.0, 0.0)  # position … jerk, yaw, yaw rate
    ref_load = (*z3, *z3, *z3, *z3, *z3, 0.0, 0.0)  # position … snap, yaw, yaw rate
    dq_load_k(np.ones(24), *cargo, *ref_load, *z3, *z3, *z3, *z3)
    dq_pose_k(np.ones(19), *uav, *ref_uav, *z3, *z3)
    dq_load_est_k(np.ones(24), ce, shared, own, False, 0.0, *z3, *z3, *cargo, *ref_load)
    dq_pose_est_k(np.ones(19), ce, shared, own, 0.0, *z3, *z3, *uav, *ref_uav)
    geo_cargo = (*up, *z3, *q1, *z3, *z3, *z3)  # UAV pose, velocity, attitude, rate, load pos, vel
    for flat in (False, True):
        for commanded in (False, True):
            geo_load_flat_k(np.ones(25), flat, commanded, *geo_cargo, *ref_load, *z3)
            geo_load_est_k(np.ones(25), ce, shared, own, flat, commanded, False, 0.0, *z3, *z3, *geo_cargo,
                           *ref_load)
            geo_load_k(np.ones(25), flat, commanded, up, z3, q1, z3, z3, z3, z3, z3, z3, z3, z3, 0.0, 0.0, z3,
                       z3, z3, z3)
    geo_pose_flat_k(np.ones(17), *uav, *ref_uav)
    geo_pose_est_k(np.ones(17), ce, shared, own, 0.0, *z3, *z3, *uav, *ref_uav)
    geo_pose_k(np.ones(17), z3, z3, q1, z3, z3, z3, z3, z3, 0.0, 0.0, z3, z3)
    estimate_k(ce, shared, own, 0.0, False, False, *z3, *z3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    estimate_thrust_k(own, 0.0, 1.0, *q1)
    from companion.control.preview import warm_up as preview_warm_up

    preview_warm_up()
    _warmed = True
