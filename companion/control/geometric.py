"""The geometric baseline: Sreenath, Lee & Kumar, CDC 2013 (taut cable) and Lee, Leok &
McClamroch 2010 (SE(3), UAV alone), in the project's convention.

Convention: inertial ENU, gravity −g e3; p (the cable direction) points **from the load to the
UAV**, T_v = T_l + l p. Sreenath's q points from the quadrotor to the load, so q = −p; every
formula below is the paper's rewritten with that substitution (derivation in docs/control.md
and below). With t ≥ 0 the tension, Newton's laws give
  m (T̈_l + g e3) = (p·F + m_v l |ṗ|²) p,        m = m_v + m_l,
  m_v l (p̈ + |ṗ|² p) = (I − p pᵀ) F.
GeometricLoadController (taut cable):
  A  = −k_x e_x − k_v e_v + m (ẍ_d + g e3) − m_v l |ṗ|² p          (their A with q = −p)
  p_c = A/|A|                                                       (their q_d = −A/|A|)
  F_n = (A·p) p                                                     (along the cable)
  e_p = p × (p × p_c),  e_ṗ = ṗ − (p_d × ṗ_d) × p                   (on S²)
  F_pd = −k_q e_p − k_w e_ṗ                                        (positive gains here: in
         our convention (I − ppᵀ)F pushes p forward; the MATLAB stores them negative)
  F_ff = m_v l ⟨p, p_d × ṗ_d⟩ (p × ṗ) + m_v l (p_d × p̈_d) × p      (enters with + here)
  F = F_n + F_pd + F_ff.
  At p = p_d the cable loop is m_v l δ̈ = −k_q δ − k_w δ̇ and the load loop m ë = −k_x e − k_v ė.
The feed-forward p_d, ṗ_d, p̈_d are those of the flat reference, p_d = (ẍ_d + g e3)/|ẍ_d + g e3|,
computed **analytically** from the reference's acceleration, jerk and snap (as the authors'
get_nom_traj does by differential flatness); the error uses p_c, which includes the feedback.
GeometricPoseController (slack cable, the UAV alone, target "uav"):
  F = −k_x_uav e_x − k_v_uav e_v + m_v (ẍ_d + g e3).
Attitude (both, Lee 2010): b3_c = F/|F|, b1_c from the desired yaw ψ: b2_c = (b3_c × b1_d)/|·|
with b1_d = (cos ψ, sin ψ, 0), b1_c = b2_c × b3_c; e_R = ½ (R_cᵀR − RᵀR_c)^∨,
e_Ω = Ω − RᵀR_c Ω_c, M = −k_R e_R − k_Ω e_Ω + Ω × JΩ − J (Ω̂ RᵀR_c Ω_c − RᵀR_c Ω̇_c).
Thrust: `thrust_n` = F·R e3 (Lee's projection on the current body axis; equals |F| once the
attitude has converged), floored at 0. Ω_c comes analytically from Ḟ: UAV alone Ḟ = m_v j_d
(exact); taut, by default (`feedforward="commanded"`, Lee 2010 and the DQ law) Ḟ ≈ Ȧ, the rate of
the commanded force with the feedback in it, and the cable jerk in Ä is the designed one
(e⃛ = Ȧ/m − j_d); with `feedforward="nominal"` (the earlier baseline) Ḟ = m j_d + m_v l p⃛_d of the
flat reference (5th derivative of the load position taken as zero) and the cable jerk is the
measured one. With the default the law equals DQ's except for the −m_v l |ṗ|² p term inside A
(docs/control.md §8).
Ω̇_c is taken as zero (it needs F̈, i.e. the 6th derivative). Outputs: attitude setpoint R_c as a
quaternion, thrust, Ω_c as body-rate feed-forward, and M as torque_flu_nm.

Gains (companion.control.gains.GeometricGains, physical units, per axis): k_x, k_v (N/m, N s/m)
and k_q, k_w (N, N s) per inertial axis; k_R, k_Omega (N m/rad, N m s/rad) per body axis;
k_x_uav, k_v_uav for the pose controller. Pure core, plain floats, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from companion.control.base import CommandParts, DebugEntries, EstimateArrays, with_estimate
from companion.control.geometric_kernels import (
    geo_load_est_k,
    geo_load_flat_k,
    geo_load_k,
    geo_pose_est_k,
    geo_pose_flat_k,
    geo_pose_k,
    geo_unit_vector_derivatives_k,
    lee_attitude_k,
)
from companion.model.state import CargoParams, CargoState, Command, QuatWXYZ, Reference, Vec3

__all__ = ["GeometricLoadController", "GeometricPoseController", "lee_attitude", "unit_vector_derivatives"]

# The laws are the compiled kernels companion.control.geometric_kernels.geo_load_k / geo_pose_k
# (with lee_attitude_k and geo_unit_vector_derivatives_k; one call per step through their flat
# entries geo_*_flat_k, under integral action geo_*_est_k); the classes hold gains and options
# and turn the kernels' tuples into a Command.

CABLE_FF = ("closed_loop", "flat")
# "commanded": the body-rate feed-forward differentiates the commanded force A (feedback
# included, as Lee 2010 does) and the cable jerk in Ä is the designed one (error dynamics), the
# same information the DQ law uses; "nominal": the rate feed-forward from the flat reference's
# force m j_d + m_v l p⃛_d and the cable jerk from the measured cable (the earlier baseline).
FEEDFORWARD = ("commanded", "nominal")
GAIN_NAMES = ("k_x", "k_v", "k_q", "k_w", "k_R", "k_Omega", "k_x_uav", "k_v_uav")


def _v3(x: Any) -> Vec3:
    if isinstance(x, int | float):
        return (float(x), float(x), float(x))
    return (float(x[0]), float(x[1]), float(x[2]))


def _gains(g: Any) -> dict[str, Vec3]:
    """Accept a GeometricGains-like object (attributes) or a mapping; scalars mean all axes."""
    out = {}
    for k in GAIN_NAMES:
        v = g[k] if isinstance(g, Mapping) else getattr(g, k)
        out[k] = _v3(v)
    return out


def _f3(v: Vec3) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def unit_vector_derivatives(v: Vec3, dv: Vec3, d2v: Vec3, d3v: Vec3 = (0.0, 0.0, 0.0)
                            ) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """u = v/|v| and its first three time derivatives from those of v (exact).

    With n = |v|: v = n u, so v̇ = ṅu + n u̇, v̈ = n̈u + 2ṅu̇ + n ü, v⃛ = n⃛u + 3n̈u̇ + 3ṅü + n u⃛,
    and ṅ = u·v̇, n̈ = (v̇·v̇ + v·v̈ − ṅ²)/n, n⃛ = (3 v̇·v̈ + v·v⃛ − 3ṅn̈)/n.
    """
    return geo_unit_vector_derivatives_k(_f3(v), _f3(dv), _f3(d2v), _f3(d3v))


def lee_attitude(F: Vec3, dF: Vec3, ref: Reference, state: CargoState, J: Vec3, k_R: Vec3, k_Om: Vec3
                 ) -> tuple[QuatWXYZ, float, Vec3, Vec3, float]:
    """Lee 2010 attitude law: (q_c, thrust F·R e3, Ω_c, M, |e_R|)."""
    q = state.uav_quat_wxyz
    return lee_attitude_k(_f3(F), _f3(dF), float(ref.yaw_rad), float(ref.yaw_rate_rad_s),
                          (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
                          _f3(state.uav_omega_flu_rad_s), _f3(J), _f3(k_R), _f3(k_Om))


class GeometricPoseController:
    """Lee 2010 SE(3) tracking of the UAV alone (slack cable); reference target "uav"."""

    name = "geometric_pose"
    fused_target = "uav"  # update_estimated flies UAV references

    def __init__(self, params: CargoParams, gains: Any) -> None:
        self.params = params
        g = _gains(gains)
        self.k_x, self.k_v = g["k_x_uav"], g["k_v_uav"]
        self.k_R, self.k_Om = g["k_R"], g["k_Omega"]
        self._c = np.array((params.m_v_kg, params.g_m_s2, *params.inertia_diag_kg_m2, *self.k_x, *self.k_v,
                            *self.k_R, *self.k_Om), dtype=np.float64)

    @property
    def kernel_constants(self) -> np.ndarray:
        """The law's constants as its kernels take them (what a compiled caller passes)."""
        return self._c

    def reset(self) -> None:
        """Stateless."""

    def update(self, state: CargoState, ref: Reference) -> Command:
        q, thrust, om_c, m, ex, er = geo_pose_flat_k(
            self._c, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.uav_quat_wxyz,
            *state.uav_omega_flu_rad_s, *ref.pos_enu_m, *ref.vel_enu_m_s, *ref.acc_enu_m_s2,
            *ref.jerk_enu_m_s3, ref.yaw_rad, ref.yaw_rate_rad_s)
        return Command(q, thrust, om_c, m, {"uav_pos_err_m": ex, "att_err_rad": er})

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command:
        """`update` under integral action, one compiled call (companion.control.base.FusesEstimate;
        the UAV's estimate is never cancelled at the UAV: `at_uav` is not used)."""
        f = ref if flown is None else flown
        q, thrust, om_c, m, ex, er, sigma, fx, fy = geo_pose_est_k(
            self._c, *est, state.t_s, *ref.pos_enu_m, *ref.vel_enu_m_s, *state.uav_pos_enu_m,
            *state.uav_vel_enu_m_s, *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s, *f.pos_enu_m,
            *f.vel_enu_m_s, *f.acc_enu_m_s2, *f.jerk_enu_m_s3, f.yaw_rad, f.yaw_rate_rad_s)
        debug = with_estimate({"uav_pos_err_m": ex, "att_err_rad": er}, extra, sigma, fx, fy)
        return Command(q, thrust, om_c, m, debug)

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts:
        """The fields of `update`'s Command, with the offsets added to the reference's
        acceleration and jerk (the law does not use the snap)."""
        q, thrust, om_c, m, ex, er = geo_pose_k(
            self._c, state.uav_pos_enu_m, state.uav_vel_enu_m_s, state.uav_quat_wxyz,
            state.uav_omega_flu_rad_s, ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3,
            ref.yaw_rad, ref.yaw_rate_rad_s, acc_off, jerk_off)
        return q, thrust, om_c, m, {"uav_pos_err_m": ex, "att_err_rad": er}


class GeometricLoadController:
    """Sreenath 2013 load-position + cable-direction + attitude control (taut cable); target "load"."""

    name = "geometric_load"
    fused_target = "load"  # update_estimated flies load references

    def __init__(self, params: CargoParams, gains: Any, cable_ff: str = "closed_loop",
                 feedforward: str = "commanded") -> None:
        if cable_ff not in CABLE_FF:
            raise ValueError(f"cable_ff must be one of {CABLE_FF}, got {cable_ff!r}")
        if feedforward not in FEEDFORWARD:
            raise ValueError(f"feedforward must be one of {FEEDFORWARD}, got {feedforward!r}")
        self.params = params
        self.cable_ff = cable_ff
        self.feedforward = feedforward
        g = _gains(gains)
        self.k_x, self.k_v = g["k_x"], g["k_v"]
        self.k_q, self.k_w = g["k_q"], g["k_w"]
        self.k_R, self.k_Om = g["k_R"], g["k_Omega"]
        P = params
        self._c = np.array((P.m_v_kg, P.m_total_kg, P.cable_length_m, P.g_m_s2, *P.inertia_diag_kg_m2,
                            *self.k_x, *self.k_v, *self.k_q, *self.k_w, *self.k_R, *self.k_Om),
                           dtype=np.float64)
        self._flat = cable_ff == "flat"
        self._commanded = feedforward == "commanded"
        self._force_ff: Vec3 = (0.0, 0.0, 0.0)

    @property
    def kernel_constants(self) -> np.ndarray:
        """The law's constants as its kernels take them (what a compiled caller passes)."""
        return self._c

    @property
    def kernel_flags(self) -> tuple[bool, bool]:
        """(flat cable feed-forward, commanded feed-forward): the kernels' two switches."""
        return self._flat, self._commanded

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        """A force added to the commanded UAV force before attitude, thrust and torque (an
        estimate of an external force on the UAV, cancelled; companion.control.estimation)."""
        self._force_ff = force_enu_n

    def reset(self) -> None:
        """Stateless."""

    def desired_cable(self, ref: Reference) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """p_d, ṗ_d, p̈_d, p⃛_d of the flat reference (5th derivative of the load position = 0)."""
        a = ref.acc_enu_m_s2
        return unit_vector_derivatives((a[0], a[1], a[2] + self.params.g_m_s2), ref.jerk_enu_m_s3,
                                       ref.snap_enu_m_s4)

    def update(self, state: CargoState, ref: Reference) -> Command:
        q, thrust, om_c, m, ex, cable_err, er, p_c, F = geo_load_flat_k(
            self._c, self._flat, self._commanded, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s,
            *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s, *state.load_pos_enu_m, *state.load_vel_enu_m_s,
            *ref.pos_enu_m, *ref.vel_enu_m_s, *ref.acc_enu_m_s2, *ref.jerk_enu_m_s3, *ref.snap_enu_m_s4,
            ref.yaw_rad, ref.yaw_rate_rad_s, *self._force_ff)
        return Command(q, thrust, om_c, m, _load_debug(ex, cable_err, er, p_c, F))

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command:
        """`update` under integral action, one compiled call (companion.control.base.FusesEstimate)."""
        f = ref if flown is None else flown
        q, thrust, om_c, m, ex, cable_err, er, p_c, F, sigma, fx, fy = geo_load_est_k(
            self._c, *est, self._flat, self._commanded, at_uav, state.t_s, *ref.pos_enu_m, *ref.vel_enu_m_s,
            *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s,
            *state.load_pos_enu_m, *state.load_vel_enu_m_s, *f.pos_enu_m, *f.vel_enu_m_s, *f.acc_enu_m_s2,
            *f.jerk_enu_m_s3, *f.snap_enu_m_s4, f.yaw_rad, f.yaw_rate_rad_s)
        debug = with_estimate(_load_debug(ex, cable_err, er, p_c, F), extra, sigma, fx, fy)
        return Command(q, thrust, om_c, m, debug)

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts:
        """The fields of `update`'s Command, with the offsets added to the reference's
        acceleration, jerk and snap."""
        q, thrust, om_c, m, ex, cable_err, er, p_c, F = geo_load_k(
            self._c, self._flat, self._commanded, state.uav_pos_enu_m, state.uav_vel_enu_m_s,
            state.uav_quat_wxyz, state.uav_omega_flu_rad_s, state.load_pos_enu_m, state.load_vel_enu_m_s,
            ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3, ref.snap_enu_m_s4,
            ref.yaw_rad, ref.yaw_rate_rad_s, acc_off, jerk_off, snap_off, self._force_ff)
        return q, thrust, om_c, m, _load_debug(ex, cable_err, er, p_c, F)


def _load_debug(ex: float, cable_err: float, er: float, p_c: Vec3, F: Vec3) -> dict[str, float]:
    """The load law's debug values, a fresh dict."""
    return {
        "load_pos_err_m": ex,
        "cable_dir_err_rad": cable_err,
        "att_err_rad": er,
        "p_c_x": p_c[0], "p_c_y": p_c[1], "p_c_z": p_c[2],
        # the desired cable direction under the DQ law's names (the mode machine's slack check)
        "qcd_x": p_c[0], "qcd_y": p_c[1], "qcd_z": p_c[2],
        "force_x_n": F[0], "force_y_n": F[1], "force_z_n": F[2],
    }
