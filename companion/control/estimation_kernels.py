"""Compiled kernels of the integral action and momentum observer (companion.control.estimation),
shared by both families' laws: one step of the estimate (`estimate_k`) and the thrust scale with
the observer's record of the delivered horizontal thrust (`estimate_thrust_k`). The laws' fused
steps (companion.control.kernels.dq_*_est_k, companion.control.geometric_kernels.geo_*_est_k)
call them, and so does the integral wrapper's general path; compiled by companion.jit (numba,
cache=True, no fastmath: bit-identical to the plain run). After changing this file, touch those
two (numba's cache tracks a kernel's own file only).

Constants (10, a float64 array built once by the wrapper): observer_rad_s, error_clip_m,
max_thrust_frac, max_horizontal_m_s2, m, m_v, g, k_i(3).
State (float64 arrays the kernels update in place):
  shared (3, companion.control.estimation.BiasEstimate, one per controller family): σ, f_x, f_y
  own    (7, one per companion.control.estimation.IntegralController): the last step's time,
         time set (0/1), p̂_x, p̂_y, p̂ set (0/1), and the horizontal thrust last commanded F_x, F_y
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from companion.jit import jit

__all__ = ["State", "estimate_k", "estimate_thrust_k"]

Consts = npt.NDArray[np.float64]  # the constants (layout above)
State = npt.NDArray[np.float64]  # the state, updated in place (layouts above)


@jit
def _clip(x: float, c: float) -> float:
    return c if x > c else (-c if x < -c else x)


@jit
def estimate_k(c: Consts, shared: State, own: State, t_s: float, uav_target: bool, at_uav: bool,
               px: float, py: float, pz: float, rpx: float, rpy: float, rpz: float, vx: float,
               vy: float, rvx: float, rvy: float, vux: float, vuy: float, vlx: float, vly: float
               ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """One step of the integral action / momentum observer of companion.control.estimation for
    the tracked body's position/velocity and its reference (the UAV's when `uav_target`, else the
    load's) and the UAV and load horizontal velocities; `c` the constants, `shared` and `own` the
    state (layouts in the module docstring), updated in place; `at_uav`: the horizontal estimate is
    cancelled at the UAV (no acceleration offset). Returns the new σ, f_x, f_y and the reference
    offsets a_x, a_y, j_x, j_y, s_x, s_y (as floats: plain Python floats without numba too)."""
    observer_rad_s, clip_m, max_thrust_frac, max_horizontal_m_s2 = c[0], c[1], c[2], c[3]
    m, m_v, g, ki0, ki1, ki2 = c[4], c[5], c[6], c[7], c[8], c[9]
    sigma, fx, fy = float(shared[0]), float(shared[1]), float(shared[2])
    mhx, mhy, has_mom_hat = float(own[2]), float(own[3]), own[4] != 0.0
    # horizontal momentum of what the thrust carries: the UAV alone on a slack cable, the UAV and
    # the load (m in total) on a taut one
    if uav_target:
        mom_x, mom_y = m * vux, m * vuy
    else:
        m_l = m - m_v
        mom_x, mom_y = m_v * vux + m_l * vlx, m_v * vuy + m_l * vly
    ex, ey, ez = px - rpx, py - rpy, pz - rpz
    e0, e1, e2 = _clip(ex, clip_m), _clip(ey, clip_m), _clip(ez, clip_m)
    in0, in1 = abs(ex) < clip_m, abs(ey) < clip_m
    de0, de1 = vx - rvx, vy - rvy
    dt = 0.0 if own[1] == 0.0 else max(0.0, t_s - float(own[0]))
    if dt > 0.0:  # explicit Euler at the control rate, then clamp (anti-windup)
        sigma = _clip(sigma - dt * ki2 * e2 / g, max_thrust_frac)
        lim_f = max_horizontal_m_s2 * m
        if observer_rad_s > 0.0:
            if not has_mom_hat:
                mhx, mhy = mom_x, mom_y
                has_mom_hat = True
            else:
                # p̂̇ = F + d̂, d̂ = L (p − p̂): d̂̇ = L (d − d̂); compensation f = −d̂ (F: own[5:7],
                # the horizontal thrust last commanded)
                dhx, dhy = -fx, -fy
                mhx, mhy = mhx + dt * (float(own[5]) + dhx), mhy + dt * (float(own[6]) + dhy)
                fx = _clip(-observer_rad_s * (mom_x - mhx), lim_f)
                fy = _clip(-observer_rad_s * (mom_y - mhy), lim_f)
        else:
            fx = _clip(fx - dt * ki0 * m * e0, lim_f)
            fy = _clip(fy - dt * ki1 * m * e1, lim_f)
    shared[0], shared[1], shared[2] = sigma, fx, fy
    own[0], own[1], own[2], own[3], own[4] = t_s, 1.0, mhx, mhy, 1.0 if has_mom_hat else 0.0
    aox, aoy = (0.0, 0.0) if at_uav else (fx / m, fy / m)
    if observer_rad_s > 0.0:  # a filtered estimate: its rate is not fed forward
        jox = joy = sox = soy = 0.0
    else:
        jox, joy = -ki0 * e0, -ki1 * e1
        sox = -ki0 * de0 if in0 else 0.0
        soy = -ki1 * de1 if in1 else 0.0
    return (sigma, fx, fy, aox, aoy, jox, joy, sox, soy)


@jit
def estimate_thrust_k(own: State, sigma: float, thrust_raw_n: float, qw: float, qx: float, qy: float,
                      qz: float) -> float:
    """The thrust the law asked for (`thrust_raw_n`) scaled by (1 + σ): the plant's scale is
    1/(1+σ), so the command delivers thrust_raw; the scale multiplies the whole collective
    (feedback included: a wrong hover thrust scales every vertical gain too, an additive offset
    would not undo that). Records the horizontal thrust the estimate says is delivered, thrust_raw
    along the measured body z (the observer must not see σ's own correction), in own[5:7]."""
    own[5] = thrust_raw_n * (2.0 * (qx * qz + qw * qy))
    own[6] = thrust_raw_n * (2.0 * (qy * qz - qw * qx))
    return thrust_raw_n * (1.0 + sigma)
