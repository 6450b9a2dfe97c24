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

import math
from collections.abc import Mapping
from typing import Any

from companion.algebra.quaternion import Quaternion
from companion.model.state import CargoParams, CargoState, Command, QuatWXYZ, Reference, Vec3
from companion.model.vec3 import cross3 as _cross
from companion.model.vec3 import dot3 as _dot
from companion.model.vec3 import norm3 as _norm
from companion.model.vec3 import scale3 as _sc
from companion.model.vec3 import sub3 as _sub

__all__ = ["GeometricLoadController", "GeometricPoseController", "lee_attitude", "unit_vector_derivatives"]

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


def _add(a: Vec3, b: Vec3, c: Vec3 | None = None, d: Vec3 | None = None) -> Vec3:
    if c is None:
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
    if d is None:
        return (a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2])
    return (a[0] + b[0] + c[0] + d[0], a[1] + b[1] + c[1] + d[1], a[2] + b[2] + c[2] + d[2])


def _pd(k1: Vec3, e1: Vec3, k2: Vec3, e2: Vec3) -> Vec3:
    """−k1 e1 − k2 e2 (per axis)."""
    return (-k1[0] * e1[0] - k2[0] * e2[0], -k1[1] * e1[1] - k2[1] * e2[1], -k1[2] * e1[2] - k2[2] * e2[2])


def _mul(k: Vec3, a: Vec3) -> Vec3:
    return (k[0] * a[0], k[1] * a[1], k[2] * a[2])


def unit_vector_derivatives(v: Vec3, dv: Vec3, d2v: Vec3, d3v: Vec3 = (0.0, 0.0, 0.0)
                            ) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """u = v/|v| and its first three time derivatives from those of v (exact).

    With n = |v|: v = n u, so v̇ = ṅu + n u̇, v̈ = n̈u + 2ṅu̇ + n ü, v⃛ = n⃛u + 3n̈u̇ + 3ṅü + n u⃛,
    and ṅ = u·v̇, n̈ = (v̇·v̇ + v·v̈ − ṅ²)/n, n⃛ = (3 v̇·v̈ + v·v⃛ − 3ṅn̈)/n.
    """
    n = _norm(v)
    if n < 1e-9:  # undefined direction (a free-fall reference): no feed-forward
        return (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    u = _sc(1.0 / n, v)
    n1 = _dot(u, dv)
    n2 = (_dot(dv, dv) + _dot(v, d2v) - n1 * n1) / n
    n3 = (3.0 * _dot(dv, d2v) + _dot(v, d3v) - 3.0 * n1 * n2) / n
    u1 = _sc(1.0 / n, _add(dv, _sc(-n1, u)))
    u2 = _sc(1.0 / n, _add(d2v, _sc(-n2, u), _sc(-2.0 * n1, u1)))
    u3 = _sc(1.0 / n, _add(d3v, _sc(-n3, u), _sc(-3.0 * n2, u1), _sc(-3.0 * n1, u2)))
    return u, u1, u2, u3


def _rotation_from_force(F: Vec3, dF: Vec3, yaw: float, yaw_rate: float, R_now: tuple[Vec3, Vec3, Vec3]
                         ) -> tuple[tuple[Vec3, Vec3, Vec3], Vec3]:
    """(R_c as columns (b1, b2, b3), Ω_c body) from the force, its rate, the yaw and its rate."""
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
        b1n = R_now[0]
        b2 = _cross(b3, b1n)
        b2 = _sc(1.0 / max(_norm(b2), 1e-12), b2)
        return (_cross(b2, b3), b2, b3), (0.0, 0.0, 0.0)
    dC = _add(_cross(db3, b1d), _cross(b3, db1d))
    b2 = _sc(1.0 / nc, C)
    db2 = _sc(1.0 / nc, _add(dC, _sc(-_dot(b2, dC), b2)))
    b1 = _cross(b2, b3)
    db1 = _add(_cross(db2, b3), _cross(b2, db3))
    # Ω^ = R_cᵀ Ṙ_c: Ω_x = b3·ḃ2, Ω_y = b1·ḃ3, Ω_z = b2·ḃ1
    return (b1, b2, b3), (_dot(b3, db2), _dot(b1, db3), _dot(b2, db1))


def _columns(q: QuatWXYZ) -> tuple[Vec3, Vec3, Vec3]:
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)),
        (2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + w * x)),
        (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def lee_attitude(F: Vec3, dF: Vec3, ref: Reference, state: CargoState, J: Vec3, k_R: Vec3, k_Om: Vec3
                 ) -> tuple[QuatWXYZ, float, Vec3, Vec3, float]:
    """Lee 2010 attitude law: (q_c, thrust F·R e3, Ω_c, M, |e_R|)."""
    R = _columns(state.uav_quat_wxyz)  # columns r1, r2, r3 of R (body axes in ENU)
    Rc, Om_c = _rotation_from_force(F, dF, ref.yaw_rad, ref.yaw_rate_rad_s, R)
    # RᵀR_c[i][j] = r_i · c_j
    RtRc = ((_dot(R[0], Rc[0]), _dot(R[0], Rc[1]), _dot(R[0], Rc[2])),
            (_dot(R[1], Rc[0]), _dot(R[1], Rc[1]), _dot(R[1], Rc[2])),
            (_dot(R[2], Rc[0]), _dot(R[2], Rc[1]), _dot(R[2], Rc[2])))
    # e_R = ½ (R_cᵀR − RᵀR_c)^∨ with (R_cᵀR) = (RᵀR_c)ᵀ: vee of the antisymmetric part of −RᵀR_c
    e_R = (0.5 * (RtRc[1][2] - RtRc[2][1]), 0.5 * (RtRc[2][0] - RtRc[0][2]), 0.5 * (RtRc[0][1] - RtRc[1][0]))
    Om_d_body = (_dot(RtRc[0], Om_c), _dot(RtRc[1], Om_c), _dot(RtRc[2], Om_c))  # RᵀR_c Ω_c
    Om = state.uav_omega_flu_rad_s
    e_Om = (Om[0] - Om_d_body[0], Om[1] - Om_d_body[1], Om[2] - Om_d_body[2])
    JOm = (J[0] * Om[0], J[1] * Om[1], J[2] * Om[2])
    gyro = _cross(Om, JOm)
    hat = _cross(Om, Om_d_body)  # Ω̂ RᵀR_c Ω_c   (Ω̇_c = 0)
    M = (
        -k_R[0] * e_R[0] - k_Om[0] * e_Om[0] + gyro[0] - J[0] * hat[0],
        -k_R[1] * e_R[1] - k_Om[1] * e_Om[1] + gyro[1] - J[1] * hat[1],
        -k_R[2] * e_R[2] - k_Om[2] * e_Om[2] + gyro[2] - J[2] * hat[2],
    )
    thrust = max(0.0, _dot(F, R[2]))
    b1, b2, b3 = Rc
    q = Quaternion.from_rotation_matrix(((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2])))
    return q.as_tuple(), thrust, Om_c, M, _norm(e_R)


class GeometricPoseController:
    """Lee 2010 SE(3) tracking of the UAV alone (slack cable); reference target "uav"."""

    name = "geometric_pose"

    def __init__(self, params: CargoParams, gains: Any) -> None:
        self.params = params
        g = _gains(gains)
        self.k_x, self.k_v = g["k_x_uav"], g["k_v_uav"]
        self.k_R, self.k_Om = g["k_R"], g["k_Omega"]

    def reset(self) -> None:
        """Stateless."""

    def update(self, state: CargoState, ref: Reference) -> Command:
        p = self.params
        mv, grav = p.m_v_kg, p.g_m_s2
        e_x = _sub(state.uav_pos_enu_m, ref.pos_enu_m)
        e_v = _sub(state.uav_vel_enu_m_s, ref.vel_enu_m_s)
        a = ref.acc_enu_m_s2
        F = _add(_pd(self.k_x, e_x, self.k_v, e_v),
                 (mv * a[0], mv * a[1], mv * (a[2] + grav)))
        dF = _sc(mv, ref.jerk_enu_m_s3)
        q, thrust, Om_c, M, eR = lee_attitude(F, dF, ref, state, p.inertia_diag_kg_m2, self.k_R, self.k_Om)
        return Command(q, thrust, Om_c, M, {"uav_pos_err_m": _norm(e_x), "att_err_rad": eR})


class GeometricLoadController:
    """Sreenath 2013 load-position + cable-direction + attitude control (taut cable); target "load"."""

    name = "geometric_load"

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
        self._force_ff: Vec3 = (0.0, 0.0, 0.0)

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        """A force added to the commanded UAV force before attitude, thrust and torque (an
        estimate of an external force on the UAV, cancelled; companion.control.estimation)."""
        self._force_ff = force_enu_n

    def reset(self) -> None:
        """Stateless."""

    def desired_cable(self, ref: Reference) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """p_d, ṗ_d, p̈_d, p⃛_d of the flat reference (5th derivative of the load position = 0)."""
        grav = self.params.g_m_s2
        a = ref.acc_enu_m_s2
        return unit_vector_derivatives((a[0], a[1], a[2] + grav), ref.jerk_enu_m_s3, ref.snap_enu_m_s4)

    def update(self, state: CargoState, ref: Reference) -> Command:
        P = self.params
        mv, m, l, grav = P.m_v_kg, P.m_total_kg, P.cable_length_m, P.g_m_s2
        xq, xl = state.uav_pos_enu_m, state.load_pos_enu_m
        d = _sub(xq, xl)
        nd = _norm(d)
        p = _sc(1.0 / nd, d) if nd > 1e-9 else (0.0, 0.0, 1.0)
        # ṗ from the velocities, projected on the tangent plane (exact for a taut cable)
        dv = _sub(state.uav_vel_enu_m_s, state.load_vel_enu_m_s)
        pdot = _sc(1.0 / l, _add(dv, _sc(-_dot(dv, p), p)))
        e_x = _sub(xl, ref.pos_enu_m)
        e_v = _sub(state.load_vel_enu_m_s, ref.vel_enu_m_s)
        a = ref.acc_enu_m_s2
        kx, kv = self.k_x, self.k_v
        A = _add(_pd(kx, e_x, kv, e_v),
                 (m * a[0], m * a[1], m * (a[2] + grav)), _sc(-mv * l * _dot(pdot, pdot), p))
        nA = _norm(A)
        p_cmd = _sc(1.0 / nA, A) if nA > 1e-9 else p
        F_n = _sc(_dot(A, p), p)
        # flat-reference cable direction and its derivatives (analytic, from acc, jerk, snap)
        p_f, dp_f, d2p_f, d3p_f = self.desired_cable(ref)
        if self.cable_ff == "flat" or nA <= 1e-9:
            p_d, dp_d, d2p_d = p_f, dp_f, d2p_f
        else:
            # derivatives of p_cmd = A/|A| itself: Ȧ, Ä from the reference's jerk and snap and the
            # load acceleration this law realises at the measured cable direction,
            # ẍ_L = (A·p) p/m − g e3, and its rate (the |ṗ|² term of A is not differentiated)
            if self.feedforward == "commanded":
                # taut model: m ẍ_L = (p·F + m_v l |ṗ|²) p − m g e3 with p·F = A·p, i.e. the
                # |ṗ|² term of A cancels in the realised acceleration
                acc_l = _add(_sc((_dot(A, p) + mv * l * _dot(pdot, pdot)) / m, p), (0.0, 0.0, -grav))
            else:
                acc_l = _add(_sc(_dot(A, p) / m, p), (0.0, 0.0, -grav))
            e_a = _sub(acc_l, a)
            dA = _add(_pd(kx, e_v, kv, e_a), _sc(m, ref.jerk_enu_m_s3))
            if self.feedforward == "commanded":
                # designed error jerk: the rate of the commanded acceleration, not the measured one
                e_j = _sub(_sc(1.0 / m, dA), ref.jerk_enu_m_s3)
            else:
                jerk_l = _sc(1.0 / m, _add(_sc(_dot(dA, p) + _dot(A, pdot), p), _sc(_dot(A, p), pdot)))
                e_j = _sub(jerk_l, ref.jerk_enu_m_s3)
            d2A = _add(_pd(kx, e_a, kv, e_j), _sc(m, ref.snap_enu_m_s4))
            p_d, dp_d, d2p_d, _ = unit_vector_derivatives(A, dA, d2A)
        w_d = _cross(p_d, dp_d)
        e_p = _cross(p, _cross(p, p_cmd))
        e_pd = _sub(pdot, _cross(w_d, p))
        F_pd = _pd(self.k_q, e_p, self.k_w, e_pd)
        F_ff = _add(_sc(mv * l * _dot(p, w_d), _cross(p, pdot)),
                    _sc(mv * l, _cross(_cross(p_d, d2p_d), p)))
        F = _add(F_n, F_pd, F_ff, self._force_ff)
        if self.feedforward == "commanded" and self.cable_ff == "closed_loop" and nA > 1e-9:
            # the rate of the commanded along-cable force, feedback included (Ḟ ≈ Ȧ)
            dF = dA
        else:
            # nominal force rate: F_nom = m(ẍ_d + g e3) + m_v l p̈_d
            dF = _add(_sc(m, ref.jerk_enu_m_s3), _sc(mv * l, d3p_f))
        q, thrust, Om_c, M, eR = lee_attitude(F, dF, ref, state, P.inertia_diag_kg_m2, self.k_R, self.k_Om)
        cable_err = math.acos(max(-1.0, min(1.0, _dot(p, p_cmd))))
        return Command(q, thrust, Om_c, M, {
            "load_pos_err_m": _norm(e_x),
            "cable_dir_err_rad": cable_err,
            "att_err_rad": eR,
            "p_c_x": p_cmd[0], "p_c_y": p_cmd[1], "p_c_z": p_cmd[2],
            # the desired cable direction under the DQ law's names (the mode machine's slack check)
            "qcd_x": p_cmd[0], "qcd_y": p_cmd[1], "qcd_z": p_cmd[2],
            "force_x_n": F[0], "force_y_n": F[1], "force_z_n": F[2],
        })
