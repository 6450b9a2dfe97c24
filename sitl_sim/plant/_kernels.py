"""Numerical kernels of the plant and the inner loop, on flat float64 arrays.

Compiled with numba (`njit(cache=True)`) when it is importable and SITL_SIM_NO_JIT is not set;
otherwise the same functions run as plain Python (correct, several times slower). Physics.py and
inner_loop.py hold the logic that is not per-step (events, impulses, contact switching).

Layouts (see physics.py for the meaning):
  x (23): UAV pos(3) vel(3) quat wxyz(4) omega FLU(3), load pos(3) vel(3), rotor thrusts(4)
  P (13): m_v, m_l, l, Jx, Jy, Jz, g, s = arm/√2, c = k_m/k_f, tau_motor, c_drag_v, c_drag_l, mu
  M (7):  taut, load_on_ground, load_stick, uav_on_ground, slip_dir_x, slip_dir_y, cable_cut (0/1)
  U (18): wrench_mode, steady thrust cmd of rotors 1..4 [N], f, tx, ty, tz (wrench mode),
          disturbance force ENU(3), torque FLU(3), load force ENU(3)
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["JIT"]

N_X = 23
_GROUND_TOL_M = 1e-9


def _identity(*args, **kwargs):
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return args[0]
    return lambda f: f


JIT = False
njit = _identity
if not os.environ.get("SITL_SIM_NO_JIT"):
    try:
        from numba import njit as _njit

        njit = _njit
        JIT = True
    except ImportError:  # pragma: no cover - numba is a dependency; this is the fallback
        pass


@njit(cache=True)
def split_wrench(s, c, thrust_n, tx, ty, tz):
    """Rotor thrusts (T1..T4) of a collective thrust and body torque, with s = arm / √2 and
    c = torque_to_thrust_m. roll = s(-T1+T2+T3-T4), pitch = s(-T1+T2-T3+T4), yaw = c(-T1-T2+T3+T4):
    orthogonal rows, so each thrust is a quarter of a signed sum."""
    a, b, d = tx / s, ty / s, tz / c
    return ((thrust_n - a - b - d) / 4.0, (thrust_n + a + b - d) / 4.0,
            (thrust_n + a - b + d) / 4.0, (thrust_n - a + b + d) / 4.0)


@njit(cache=True, fastmath=False)
def deriv(x, P, M, U, out):
    """Write dx/dt into `out` for fixed modes M and held inputs U; return (tension, load normal force)."""
    px, py, pz = x[0], x[1], x[2]
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    lx, ly, lz = x[13], x[14], x[15]
    ux, uy, uz = x[16], x[17], x[18]
    T1, T2, T3, T4 = x[19], x[20], x[21], x[22]
    m_v, m_l, ln, Jx, Jy, Jz, g = P[0], P[1], P[2], P[3], P[4], P[5], P[6]
    s, c, tau, cv, cl, mu = P[7], P[8], P[9], P[10], P[11], P[12]
    taut = M[0] > 0.5
    lg = M[1] > 0.5
    ls = M[2] > 0.5
    ug = M[3] > 0.5
    sdx, sdy = M[4], M[5]

    if U[0] > 0.5:
        f, tx, ty, tz = U[5], U[6], U[7], U[8]
        d1 = d2 = d3 = d4 = 0.0
    else:
        f = T1 + T2 + T3 + T4
        tx = s * (-T1 + T2 + T3 - T4)
        ty = s * (-T1 + T2 - T3 + T4)
        tz = c * (-T1 - T2 + T3 + T4)
        d1 = (U[1] - T1) / tau
        d2 = (U[2] - T2) / tau
        d3 = (U[3] - T3) / tau
        d4 = (U[4] - T4) / tau

    bx = 2.0 * (qx * qz + qw * qy)
    by = 2.0 * (qy * qz - qw * qx)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    gvx = f * bx + U[9] - cv * vx
    gvy = f * by + U[10] - cv * vy
    gvz = f * bz + U[11] - cv * vz - m_v * g
    glx = U[15] - cl * ux
    gly = U[16] - cl * uy
    glz = U[17] - cl * uz - m_l * g

    t = 0.0
    nrm = 0.0
    avx = avy = avz = 0.0
    alx = aly = alz = 0.0
    if taut:
        nx = (px - lx) / ln
        ny = (py - ly) / ln
        nz = (pz - lz) / ln
        rvx = vx - ux
        rvy = vy - uy
        rvz = vz - uz
        cen = (rvx * rvx + rvy * rvy + rvz * rvz) / ln
        if ug:
            # UAV held by the ground: the load swings about it, a_l·n = |Δv|²/l
            t = m_l * cen - (glx * nx + gly * ny + glz * nz)
            alx = (glx + t * nx) / m_l
            aly = (gly + t * ny) / m_l
            alz = (glz + t * nz) / m_l
        elif lg:
            gvn = gvx * nx + gvy * ny + gvz * nz
            if ls:
                t = gvn + m_v * cen
                nrm = -(glz + t * nz)
            else:
                # slipping: N = -(glz + t nz); a_lxy = (g_lxy + t n_xy - mu N d)/m_l = A0 + t A1
                a0x = (glx + mu * glz * sdx) / m_l
                a0y = (gly + mu * glz * sdy) / m_l
                a1x = (nx + mu * nz * sdx) / m_l
                a1y = (ny + mu * nz * sdy) / m_l
                den = 1.0 / m_v + a1x * nx + a1y * ny
                if den > 1e-3 / m_v:
                    t = (gvn / m_v - (a0x * nx + a0y * ny) + cen) / den
                    nrm = -(glz + t * nz)
                    alx = a0x + t * a1x
                    aly = a0y + t * a1y
                else:
                    # Painlevé-type inconsistency (sliding away under a taut cable with friction):
                    # no bounded solution; held as if sticking for this evaluation (documented limitation)
                    t = gvn + m_v * cen
                    nrm = -(glz + t * nz)
            avx = (gvx - t * nx) / m_v
            avy = (gvy - t * ny) / m_v
            avz = (gvz - t * nz) / m_v
        else:
            red = m_v * m_l / (m_v + m_l)
            t = red * ((gvx / m_v - glx / m_l) * nx + (gvy / m_v - gly / m_l) * ny
                       + (gvz / m_v - glz / m_l) * nz + cen)
            avx = (gvx - t * nx) / m_v
            avy = (gvy - t * ny) / m_v
            avz = (gvz - t * nz) / m_v
            alx = (glx + t * nx) / m_l
            aly = (gly + t * ny) / m_l
            alz = (glz + t * nz) / m_l
    else:
        if not ug:
            avx = gvx / m_v
            avy = gvy / m_v
            avz = gvz / m_v
        if lg:
            nrm = -glz
            if not ls:
                alx = (glx - mu * nrm * sdx) / m_l
                aly = (gly - mu * nrm * sdy) / m_l
        else:
            alx = glx / m_l
            aly = gly / m_l
            alz = glz / m_l

    if ug:
        for i in range(6, 13):
            out[i] = 0.0
        avx = avy = avz = 0.0
    else:
        out[6] = -0.5 * (qx * wx + qy * wy + qz * wz)
        out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
        out[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
        out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
        hx = Jx * wx
        hy = Jy * wy
        hz = Jz * wz
        out[10] = (tx + U[12] - (wy * hz - wz * hy)) / Jx
        out[11] = (ty + U[13] - (wz * hx - wx * hz)) / Jy
        out[12] = (tz + U[14] - (wx * hy - wy * hx)) / Jz
    out[0] = vx
    out[1] = vy
    out[2] = vz
    out[3] = avx
    out[4] = avy
    out[5] = avz
    out[13] = ux
    out[14] = uy
    out[15] = uz
    out[16] = alx
    out[17] = aly
    out[18] = alz
    out[19] = d1
    out[20] = d2
    out[21] = d3
    out[22] = d4
    return t, nrm


# rows of an RK4 work array W (N_W x state size): the four stages, the stage state, the result
N_W = 6


@njit(cache=True)
def rk4(x, h, P, M, U):
    """One classic RK4 step of size h from x (returns a new array)."""
    W = np.empty((N_W, x.shape[0]))
    deriv(x, P, M, U, W[0])
    rk4_into(x, h, P, M, U, W)
    return W[5].copy()


@njit(cache=True)
def rk4_into(x, h, P, M, U, W):
    """One classic RK4 step of size h from x into W[5], with W[0] already holding deriv(x) (the
    fast step has it from the mode check: evaluated once, not twice); no allocation, the hot path."""
    n = x.shape[0]
    k1, k2, k3, k4, xt, out = W[0], W[1], W[2], W[3], W[4], W[5]
    h2 = 0.5 * h
    for i in range(n):
        xt[i] = x[i] + h2 * k1[i]
    deriv(xt, P, M, U, k2)
    for i in range(n):
        xt[i] = x[i] + h2 * k2[i]
    deriv(xt, P, M, U, k3)
    for i in range(n):
        xt[i] = x[i] + h * k3[i]
    deriv(xt, P, M, U, k4)
    h6 = h / 6.0
    for i in range(n):
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@njit(cache=True)
def mode_violation(x, P, M, U, t, nrm):
    """Which mode is inconsistent at x (given the tension and normal force of deriv):
    0 none, 1 cable would push (→ slack), 2 load normal force < 0 (→ lift-off),
    3 friction exceeded (→ slip), 4 net upward force on a grounded UAV (→ take-off)."""
    taut = M[0] > 0.5
    lg = M[1] > 0.5
    ls = M[2] > 0.5
    ug = M[3] > 0.5
    if taut and t < 0.0:
        return 1
    if lg and nrm < 0.0:
        return 2
    if lg and ls:
        fx = U[15] - P[11] * x[16]
        fy = U[16] - P[11] * x[17]
        if taut:
            dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            fx += t * dx / d
            fy += t * dy / d
        ft = math.sqrt(fx * fx + fy * fy)
        if ft > P[12] * nrm and ft > 0.0:
            return 3
    if ug:
        if U[0] > 0.5:
            f = U[5]
        else:
            f = x[19] + x[20] + x[21] + x[22]
        bz = 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])
        fz = f * bz + U[11] - P[0] * P[6]
        if taut:
            dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
            fz -= t * dz / math.sqrt(dx * dx + dy * dy + dz * dz)
        if fz > 0.0:
            return 4
    return 0


@njit(cache=True)
def any_event(x, P, M):
    """True if any velocity-changing event has happened by state x (see Plant._event_fns)."""
    ln = P[2]
    if M[0] < 0.5 and M[6] < 0.5:
        d2 = (x[0] - x[13]) ** 2 + (x[1] - x[14]) ** 2 + (x[2] - x[15]) ** 2
        if (d2 - ln * ln) / (2.0 * ln) > 1e-12:
            return True
    if M[1] < 0.5 and -x[15] > 0.1 * _GROUND_TOL_M:
        return True
    if M[3] < 0.5 and -x[2] > 0.1 * _GROUND_TOL_M:
        return True
    return M[1] > 0.5 and M[2] < 0.5 and -(x[16] * M[4] + x[17] * M[5]) > 0.0


@njit(cache=True)
def project_taut(x, P, M):
    """Put x back on |T_v − T_l| = l, (v − v_l)·n = 0, moving the bodies along the cable in inverse
    proportion to their masses (a body held by the ground does not move); return the drift fixed."""
    ln = P[2]
    dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    nx, ny, nz = dx / d, dy / d, dz / d
    if M[3] > 0.5:
        wv, wl = 0.0, 1.0
    elif M[1] > 0.5:
        wv, wl = 1.0, 0.0
    else:
        m = P[0] + P[1]
        wv, wl = P[1] / m, P[0] / m
    err = d - ln
    x[0] -= wv * err * nx
    x[1] -= wv * err * ny
    x[2] -= wv * err * nz
    x[13] += wl * err * nx
    x[14] += wl * err * ny
    x[15] += wl * err * nz
    e = (x[3] - x[16]) * nx + (x[4] - x[17]) * ny + (x[5] - x[18]) * nz
    x[3] -= wv * e * nx
    x[4] -= wv * e * ny
    x[5] -= wv * e * nz
    x[16] += wl * e * nx
    x[17] += wl * e * ny
    x[18] += wl * e * nz
    return abs(err)


@njit(cache=True)
def after_step(x, P, M):
    """Renormalise the quaternion, pin grounded bodies to z = 0, project the taut constraint;
    return the constraint drift before projection (0 when slack)."""
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn
    if M[1] > 0.5:
        x[15] = 0.0
        x[18] = 0.0
    if M[3] > 0.5:
        x[2] = 0.0
    if M[0] > 0.5:
        return project_taut(x, P, M)
    return 0.0


@njit(cache=True)
def fast_step(x, h, P, M, U, W):
    """One step if nothing happens: returns (status, drift). status 0: x advanced in place;
    1: a mode is inconsistent at the start; 2: an event happens inside the step (x untouched).
    W: an RK4 work array (N_W x state size)."""
    t, nrm = deriv(x, P, M, U, W[0])
    if mode_violation(x, P, M, U, t, nrm) != 0:
        return 1, 0.0
    rk4_into(x, h, P, M, U, W)
    x1 = W[5]
    if any_event(x1, P, M):
        return 2, 0.0
    drift = after_step(x1, P, M)
    for i in range(x.shape[0]):
        x[i] = x1[i]
    return 0, drift


@njit(cache=True)
def load_disturbance(U, D, k):
    """Step k's disturbance row (force ENU, torque FLU, load force ENU) into U[9:18]."""
    for i in range(9):
        U[9 + i] = D[k, i]


@njit(cache=True)
def fast_steps(x, h, P, M, U, n, D, use_d):
    """Up to n fast steps; returns (steps done, status of the step that stopped, max drift).
    With use_d, step k first loads the disturbance row D[k] (force ENU, torque FLU, load force)
    into U[9:18]."""
    W = np.empty((N_W, x.shape[0]))
    worst = 0.0
    for k in range(n):
        if use_d:
            load_disturbance(U, D, k)
        status, drift = fast_step(x, h, P, M, U, W)
        if status != 0:
            return k, status, worst
        if drift > worst:
            worst = drift
    return n, 0, worst


# ---------------------------------------------------------------------------- inner loop
# G (gains, 25): 0-2 attitude P, 3 yaw weight, 4-6 rate P·K, 7-9 rate I·K, 10-12 rate D·K,
#   13-15 rate FF, 16-18 integrator limits, 19-21 rate limits rad/s, 22 D-term low-pass cutoff Hz
#   (IMU_DGYRO_CUTOFF), 23 gyro low-pass cutoff Hz (IMU_GYRO_CUTOFF), 24 rate-loop period s
#   (1 / IMU_INTEG_RATE)
# S (controller state, N_S): see the S_* offsets; all zero = not started (reset)
# F (filter coefficients, 6): gyro biquad (b0, b1, b2, a1, a2), then the D-term filter's alpha
S_INT = 0  # rate integrators (3)
S_PREV = 3  # previous low-passed gyro sample (3), for the angular acceleration
S_DFLT = 6  # D-term low-pass output (3): the filtered angular acceleration
S_GFLT = 9  # gyro biquad delay elements (3 axes x 2)
S_STARTED = 15
N_S = 16


@njit(cache=True)
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True)
def attitude_rate_sp(qw, qx, qy, qz, dw, dx, dy, dz, kp_r, kp_p, kp_y, yaw_w):
    """PX4's quaternion attitude law (roll/pitch first, yaw weighted); kp_y is the compensated yaw gain."""
    # body z axes in the inertial frame
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    fx = 2.0 * (dx * dz + dw * dy)
    fy = 2.0 * (dy * dz - dw * dx)
    fz = 1.0 - 2.0 * (dx * dx + dy * dy)
    # shortest arc e -> f
    cx = ey * fz - ez * fy
    cy = ez * fx - ex * fz
    cz = ex * fy - ey * fx
    w = 1.0 + ex * fx + ey * fy + ez * fz
    if w < 1e-9:
        if abs(ex) < 0.9:
            cx, cy, cz = 0.0, -ez, ey
        else:
            cx, cy, cz = ez, 0.0, -ex
        w = 0.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    rw, rx, ry, rz = w / n, cx / n, cy / n, cz / n
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        aw, ax, ay, az = dw, dx, dy, dz
    else:
        aw, ax, ay, az = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)
    mw, _, _, mz = _qmul(aw, -ax, -ay, -az, dw, dx, dy, dz)
    if mw < 0.0:
        mw, mz = -mw, -mz
    mw = min(1.0, max(-1.0, mw))
    mz = min(1.0, max(-1.0, mz))
    bw, bx, by, bz = _qmul(aw, ax, ay, az, math.cos(yaw_w * math.acos(mw)), 0.0, 0.0,
                           math.sin(yaw_w * math.asin(mz)))
    ew, ex2, ey2, ez2 = _qmul(qw, -qx, -qy, -qz, bw, bx, by, bz)
    sgn = 2.0 if ew >= 0.0 else -2.0
    return sgn * ex2 * kp_r, sgn * ey2 * kp_p, sgn * ez2 * kp_y


@njit(cache=True)
def mix(thrust_norm, r, p, y, out):
    """PX4-like quad-X allocation, airmode off (see inner_loop.mix_normalised): a fitting demand
    unchanged; else thrust lowered (never raised), roll/pitch scaled together, yaw fitted last."""
    k = 0.7071067811865476
    rp0 = k * (-r - p)
    rp1 = k * (r + p)
    rp2 = k * (r - p)
    rp3 = k * (-r + p)
    yw0 = -k * y
    yw1 = -k * y
    yw2 = k * y
    yw3 = k * y
    c = min(1.0, max(0.0, thrust_norm))
    f0 = c + rp0 + yw0
    f1 = c + rp1 + yw1
    f2 = c + rp2 + yw2
    f3 = c + rp3 + yw3
    if min(min(f0, f1), min(f2, f3)) >= 0.0 and max(max(f0, f1), max(f2, f3)) <= 1.0:
        # the whole demand fits: allocated unchanged
        out[0], out[1], out[2], out[3] = f0, f1, f2, f3
        return
    hi = max(max(rp0, rp1), max(rp2, rp3))
    lo = min(min(rp0, rp1), min(rp2, rp3))
    # Thrust is only ever lowered (airmode off): to fit the top motor when roll/pitch fit in the
    # range, or to the centred value 0.5 - (hi + lo)/2 when they do not (as PX4's thrust
    # desaturation with its half-gain equilibration ends up); never below 0.
    if hi - lo > 1.0:
        c = min(c, max(0.0, 0.5 - 0.5 * (hi + lo)))
    elif c + hi > 1.0:
        c = max(0.0, 1.0 - hi)
    # Then roll and pitch are scaled together (torque direction kept) to fit around c.
    alpha = 1.0
    if c + lo < 0.0 and lo < 0.0:
        alpha = min(alpha, c / -lo)
    if c + alpha * hi > 1.0 and hi > 0.0:
        alpha = min(alpha, (1.0 - c) / hi)
    u0 = c + alpha * rp0
    u1 = c + alpha * rp1
    u2 = c + alpha * rp2
    u3 = c + alpha * rp3
    beta = 1.0
    for ui, yi in ((u0, yw0), (u1, yw1), (u2, yw2), (u3, yw3)):
        if ui + beta * yi > 1.0 and yi > 0.0:
            beta = min(beta, (1.0 - ui) / yi)
        elif ui + beta * yi < 0.0 and yi < 0.0:
            beta = min(beta, ui / -yi)
    beta = max(0.0, beta)
    out[0] = min(1.0, max(0.0, u0 + beta * yw0))
    out[1] = min(1.0, max(0.0, u1 + beta * yw1))
    out[2] = min(1.0, max(0.0, u2 + beta * yw2))
    out[3] = min(1.0, max(0.0, u3 + beta * yw3))


@njit(cache=True)
def _biquad_coeffs(fs_hz, fc_hz, out, j):
    """2nd-order Butterworth low-pass (bilinear transform) at fc for sample rate fs into out[j:j+5];
    a cutoff <= 0 or at/above Nyquist gives a pass-through (b0 = 1), as PX4 disables the filter."""
    if fc_hz <= 0.0 or fc_hz >= 0.5 * fs_hz:
        out[j], out[j + 1], out[j + 2], out[j + 3], out[j + 4] = 1.0, 0.0, 0.0, 0.0, 0.0
        return
    w = math.tan(math.pi * fc_hz / fs_hz)
    r2 = math.sqrt(2.0)
    c = 1.0 + r2 * w + w * w
    b0 = w * w / c
    out[j], out[j + 1], out[j + 2] = b0, 2.0 * b0, b0
    out[j + 3] = 2.0 * (w * w - 1.0) / c
    out[j + 4] = (1.0 - r2 * w + w * w) / c


@njit(cache=True)
def filter_coeffs(G, period_s):
    """Coefficients at the rate loop's sample rate: the gyro's 2nd-order Butterworth (PX4's
    LowPassFilter2p) and the D term's first-order alpha = dt / (dt + 1 / (2 pi fc)) (PX4's
    AlphaFilter on the angular acceleration; cutoff <= 0: unfiltered)."""
    F = np.empty(6)
    _biquad_coeffs(1.0 / period_s, G[23], F, 0)
    F[5] = period_s / (period_s + 1.0 / (2.0 * math.pi * G[22])) if G[22] > 0.0 else 1.0
    return F


@njit(cache=True)
def _biquad(v, F, j, S, k):
    """One sample through the biquad F[j:j+5] with delay elements S[k], S[k+1] (direct form II)."""
    w = v - F[j + 3] * S[k] - F[j + 4] * S[k + 1]
    y = F[j] * w + F[j + 1] * S[k] + F[j + 2] * S[k + 1]
    S[k + 1] = S[k]
    S[k] = w
    return y


@njit(cache=True)
def _biquad_reset(v, F, j, S, k):
    """Delay elements of a filter settled at the constant input v."""
    den = 1.0 + F[j + 3] + F[j + 4]
    w = v / den if abs(den) > 1e-12 else v
    S[k] = w
    S[k + 1] = w


@njit(cache=True)
def controller_step(x, hc, M, U, use_att, qd, sp_in, thrust_norm, G, S, F, tmax, eta, last):
    """One rate-loop update (period hc) on the current plant state, as PX4 runs it once per gyro
    sample: gyro low-passed (IMU_GYRO_CUTOFF), angular acceleration from the difference of the
    low-passed samples, itself low-passed (IMU_DGYRO_CUTOFF, first order) for the D term; rate
    setpoint (attitude law or given), rate PID, mixer; writes the rotor thrust commands into U[1:5]
    (held until the next update) and last = [rate_sp(3), torque_norm(3), rotor_cmd(4)]."""
    if use_att:
        sx, sy, sz = attitude_rate_sp(x[6], x[7], x[8], x[9], qd[0], qd[1], qd[2], qd[3],
                                      G[0], G[1], G[2], G[3])
        sx += sp_in[0]
        sy += sp_in[1]
        sz += sp_in[2]
    else:
        sx, sy, sz = sp_in[0], sp_in[1], sp_in[2]
    sx = min(G[19], max(-G[19], sx))
    sy = min(G[20], max(-G[20], sy))
    sz = min(G[21], max(-G[21], sz))
    if S[S_STARTED] < 0.5:
        for i in range(3):
            S[S_PREV + i] = x[10 + i]
            _biquad_reset(x[10 + i], F, 0, S, S_GFLT + 2 * i)
            S[S_DFLT + i] = 0.0
        S[S_STARTED] = 1.0
    sp0 = sx
    sp1 = sy
    sp2 = sz
    landed = M[3] > 0.5
    i400 = math.radians(400.0)
    for i in range(3):
        # PX4 (VehicleAngularVelocity): the gyro through its low-pass, in place; the D term's
        # angular acceleration is the difference of those filtered samples, then an AlphaFilter
        rate = _biquad(x[10 + i], F, 0, S, S_GFLT + 2 * i)
        S[S_DFLT + i] += F[5] * ((rate - S[S_PREV + i]) / hc - S[S_DFLT + i])
        acc = S[S_DFLT + i]
        S[S_PREV + i] = rate
        spi = sp0 if i == 0 else (sp1 if i == 1 else sp2)
        err = spi - rate
        last[3 + i] = G[4 + i] * err + S[S_INT + i] - G[10 + i] * acc + G[13 + i] * spi
        if not landed:  # integrators frozen while landed
            fac = max(0.0, 1.0 - (err / i400) ** 2)
            S[S_INT + i] = min(G[16 + i], max(-G[16 + i], S[S_INT + i] + fac * G[7 + i] * err * hc))
    last[0], last[1], last[2] = sx, sy, sz
    cmd = last[6:10]
    mix(thrust_norm, last[3], last[4], last[5], cmd)
    for i in range(4):
        U[1 + i] = min(1.0, max(0.0, cmd[i])) * tmax * eta[i]
    U[0] = 0.0


@njit(cache=True)
def inner_steps(x, h, P, M, U, n, use_att, qw, qx, qy, qz, qd, sp_in, thrust_norm, G, S, tmax, eta,
                last, D, use_d, k0):
    """Up to n physics steps from the plant's step number k0 (t / h), the rate loop updating at the
    steps whose number is a multiple of round(G[24] / h) (gyro samples at fixed times, whatever the
    caller's chunks), and at the first step after a reset; its output held in between, as PX4's
    motor outputs are between gyro samples. Returns (steps done, status, max drift); when
    status != 0 U holds the failing step's rotor commands and disturbance. D, use_d as in
    fast_steps. The attitude setpoint (qw, qx, qy, qz) is written into qd first (the caller's
    record of it; four floats cross from Python faster than a filled array)."""
    qd[0], qd[1], qd[2], qd[3] = qw, qx, qy, qz
    W = np.empty((N_W, x.shape[0]))
    nc = max(1, round(G[24] / h))
    F = filter_coeffs(G, nc * h)
    worst = 0.0
    for k in range(n):
        if use_d:
            load_disturbance(U, D, k)
        if S[S_STARTED] < 0.5 or (k0 + k) % nc == 0:
            controller_step(x, nc * h, M, U, use_att, qd, sp_in, thrust_norm, G, S, F, tmax, eta, last)
        status, drift = fast_step(x, h, P, M, U, W)
        if status != 0:
            return k, status, worst
        if drift > worst:
            worst = drift
    return n, 0, worst
