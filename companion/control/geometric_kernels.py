"""Compiled numeric kernels of the geometric baseline (companion.control.geometric: Sreenath 2013
load law, Lee 2010 pose and attitude laws), on 3-tuples: the laws themselves, no second Python copy.
Compiled by companion.jit (numba, cache=True, no fastmath: bit-identical to the plain run).

A kernel calls only kernels of this file (numba's cache tracks the caller's file only); the
outside callees are the Shepperd matrix → quaternion of companion.algebra.quaternion, compiled
here, and the integral action's kernels estimate_k / estimate_thrust_k of
companion.control.estimation_kernels (one implementation for both families): after changing any of them,
touch this file.

Constant layouts (float64 arrays built once by the controller):
  load (25): m_v, m, l, g, J(3), k_x(3), k_v(3), k_q(3), k_w(3), k_R(3), k_Omega(3)
  pose (17): m_v, g, J(3), k_x_uav(3), k_v_uav(3), k_R(3), k_Omega(3)
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from companion.algebra.quaternion import quat_from_rotation_matrix
from companion.control.estimation_kernels import State, estimate_k, estimate_thrust_k
from companion.jit import jit

__all__ = ["geo_load_est_k", "geo_load_flat_k", "geo_load_k", "geo_pose_est_k", "geo_pose_flat_k",
           "geo_pose_k", "geo_unit_vector_derivatives_k", "lee_attitude_k"]

Q4 = tuple[float, float, float, float]
V3 = tuple[float, float, float]
Consts = npt.NDArray[np.float64]  # a law's constants (layouts above)

# The helpers keep the Python law's association order (a + b + c left to right, −k1 e1 − k2 e2),
# so the compiled law rounds exactly as the plain one did.


@jit
def _add(a: V3, b: V3) -> V3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit
def _add3(a: V3, b: V3, c: V3) -> V3:
    return (a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2])


@jit
def _add4(a: V3, b: V3, c: V3, d: V3) -> V3:
    return (a[0] + b[0] + c[0] + d[0], a[1] + b[1] + c[1] + d[1], a[2] + b[2] + c[2] + d[2])


@jit
def _sub(a: V3, b: V3) -> V3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit
def _sc(s: float, a: V3) -> V3:
    return (s * a[0], s * a[1], s * a[2])


@jit
def _dot(a: V3, b: V3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit
def _cross(a: V3, b: V3) -> V3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def _norm(a: V3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jit
def _pd(k1: V3, e1: V3, k2: V3, e2: V3) -> V3:
    """−k1 e1 − k2 e2 (per axis)."""
    return (-k1[0] * e1[0] - k2[0] * e2[0], -k1[1] * e1[1] - k2[1] * e2[1], -k1[2] * e1[2] - k2[2] * e2[2])


_quat_from_matrix = jit(quat_from_rotation_matrix)


@jit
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


@jit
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


@jit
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


@jit
def geo_pose_k(c: Consts, p: V3, v: V3, q: Q4, Om: V3, pd: V3, vd: V3, a: V3, j: V3,
               yaw: float, yaw_rate: float, a_off: V3, j_off: V3
               ) -> tuple[Q4, float, V3, V3, float, float]:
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


@jit
def geo_load_k(c: Consts, flat: bool, commanded: bool, xq: V3, vq: V3, q: Q4, Om: V3, xl: V3, vl: V3,
               pd: V3, vd: V3, a: V3, jerk: V3, snap: V3, yaw: float, yaw_rate: float, a_off: V3,
               j_off: V3, s_off: V3, force_ff: V3
               ) -> tuple[Q4, float, V3, V3, float, float, float, V3, V3]:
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


# --- one call per control step: flat floats in (cheaper to pass than tuples), the laws above ---


@jit
def geo_pose_flat_k(c: Consts, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
                    qw: float, qx: float, qy: float, qz: float, wx: float, wy: float, wz: float,
                    pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float,
                    ax: float, ay: float, az: float, jx: float, jy: float, jz: float, yaw: float,
                    yaw_rate: float) -> tuple[Q4, float, V3, V3, float, float]:
    """geo_pose_k without offsets, on flat floats."""
    z3 = (0.0, 0.0, 0.0)
    return geo_pose_k(c, (px, py, pz), (vx, vy, vz), (qw, qx, qy, qz), (wx, wy, wz), (pdx, pdy, pdz),
                      (vdx, vdy, vdz), (ax, ay, az), (jx, jy, jz), yaw, yaw_rate, z3, z3)


@jit
def geo_pose_est_k(c: Consts, ce: Consts, shared: State, own: State, t_s: float, tpx: float,
                   tpy: float, tpz: float, tvx: float, tvy: float, tvz: float, px: float, py: float,
                   pz: float, vx: float, vy: float, vz: float, qw: float, qx: float, qy: float, qz: float,
                   wx: float, wy: float, wz: float, pdx: float, pdy: float, pdz: float, vdx: float,
                   vdy: float, vdz: float, ax: float, ay: float, az: float, jx: float, jy: float,
                   jz: float, yaw: float, yaw_rate: float
                   ) -> tuple[Q4, float, V3, V3, float, float, float, float, float]:
    """One control step of the Lee pose law under integral action (a UAV reference), in one call:
    estimate_k for the UAV and the tracked reference position/velocity tp, tv, the law for its
    reference pd … with the estimate's offsets, estimate_thrust_k (companion.control.estimation_kernels).
    Returns geo_pose_k's values with the thrust scaled, then σ, f_x, f_y."""
    sigma, fx, fy, aox, aoy, jox, joy, _sox, _soy = estimate_k(
        ce, shared, own, t_s, True, False, px, py, pz, tpx, tpy, tpz, vx, vy, tvx, tvy, vx, vy, 0.0, 0.0)
    q, thrust, om_c, m, ex, er = geo_pose_k(c, (px, py, pz), (vx, vy, vz), (qw, qx, qy, qz), (wx, wy, wz),
                                            (pdx, pdy, pdz), (vdx, vdy, vdz), (ax, ay, az), (jx, jy, jz),
                                            yaw, yaw_rate, (aox, aoy, 0.0), (jox, joy, 0.0))
    thrust = estimate_thrust_k(own, sigma, thrust, qw, qx, qy, qz)
    return q, thrust, om_c, m, ex, er, sigma, fx, fy


@jit
def geo_load_flat_k(c: Consts, flat: bool, commanded: bool, pux: float, puy: float, puz: float,
                    vux: float, vuy: float, vuz: float, qw: float, qx: float, qy: float, qz: float,
                    wx: float, wy: float, wz: float, plx: float, ply: float, plz: float, vlx: float,
                    vly: float, vlz: float, pdx: float, pdy: float, pdz: float, vdx: float, vdy: float,
                    vdz: float, ax: float, ay: float, az: float, jx: float, jy: float, jz: float,
                    sx: float, sy: float, sz: float, yaw: float, yaw_rate: float, ffx: float,
                    ffy: float, ffz: float) -> tuple[Q4, float, V3, V3, float, float, float, V3, V3]:
    """geo_load_k without offsets, on flat floats."""
    z3 = (0.0, 0.0, 0.0)
    return geo_load_k(c, flat, commanded, (pux, puy, puz), (vux, vuy, vuz), (qw, qx, qy, qz), (wx, wy, wz),
                      (plx, ply, plz), (vlx, vly, vlz), (pdx, pdy, pdz), (vdx, vdy, vdz), (ax, ay, az),
                      (jx, jy, jz), (sx, sy, sz), yaw, yaw_rate, z3, z3, z3, (ffx, ffy, ffz))


@jit
def geo_load_est_k(c: Consts, ce: Consts, shared: State, own: State, flat: bool, commanded: bool,
                   at_uav: bool, t_s: float, tpx: float, tpy: float, tpz: float, tvx: float,
                   tvy: float, tvz: float, pux: float, puy: float, puz: float, vux: float, vuy: float,
                   vuz: float, qw: float, qx: float, qy: float, qz: float, wx: float, wy: float,
                   wz: float, plx: float, ply: float, plz: float, vlx: float, vly: float, vlz: float,
                   pdx: float, pdy: float, pdz: float, vdx: float, vdy: float, vdz: float, ax: float,
                   ay: float, az: float, jx: float, jy: float, jz: float, sx: float, sy: float,
                   sz: float, yaw: float, yaw_rate: float
                   ) -> tuple[Q4, float, V3, V3, float, float, float, V3, V3, float, float, float]:
    """One control step of the Sreenath load law under integral action (a load reference), in one
    call: estimate_k for the load and the tracked reference position/velocity tp, tv, the law for
    its reference pd … with the estimate's offsets (and, `at_uav`, the horizontal estimate
    cancelled in the UAV force), estimate_thrust_k (companion.control.estimation_kernels). Returns
    geo_load_k's values with the thrust scaled, then σ, f_x, f_y."""
    sigma, fx, fy, aox, aoy, jox, joy, sox, soy = estimate_k(
        ce, shared, own, t_s, False, at_uav, plx, ply, plz, tpx, tpy, tpz, vlx, vly, tvx, tvy, vux, vuy, vlx,
        vly)
    ff = (fx, fy, 0.0) if at_uav else (0.0, 0.0, 0.0)
    q, thrust, om_c, m, ex, cable_err, er, p_c, F = geo_load_k(
        c, flat, commanded, (pux, puy, puz), (vux, vuy, vuz), (qw, qx, qy, qz), (wx, wy, wz), (plx, ply, plz),
        (vlx, vly, vlz), (pdx, pdy, pdz), (vdx, vdy, vdz), (ax, ay, az), (jx, jy, jz), (sx, sy, sz), yaw,
        yaw_rate, (aox, aoy, 0.0), (jox, joy, 0.0), (sox, soy, 0.0), ff)
    thrust = estimate_thrust_k(own, sigma, thrust, qw, qx, qy, qz)
    return q, thrust, om_c, m, ex, cable_err, er, p_c, F, sigma, fx, fy
