"""The dual-quaternion UAV pose controller for a slack cable (paper eq:control zero, eq:tau_u, eq:F_u).

Pure core, plain floats. Derivation: docs/control.md. The UAV pose is the unit DQ
q̂ = r + ½ r T^b ε and its body twist ξ̂ = ω + v^b ε (v^b = Rᵀ Ṫ); the errors are
q̂_e = q̂_d* ⊗ q̂ and ξ̂_e = ξ̂ − Ad_{q̂_e*} ξ̂_d (companion.algebra.dual_quaternion.pose_error / twist_error), so

    2 ln q̂_e = θ_e + T_e ε,   T_e = Rᵀ(T − T_d)           (log_decoupled, the paper's ln)
    ξ̂_e dual  = Rᵀ(Ṫ − Ṫ_d)                              (with the desired twist's ω_d = 0, below)

and the law û = −2 k_pv ln q̂_e − k_vv ξ̂_e − F̂ + E ξ̂_d makes each part a linear second-order
error system. Its dual part (gains k_pv.dual, k_vv.dual, per BODY axis):

    d/dt(ξ̂_e dual) = −k_p T_e − k_v ξ_e,dual   ⇒   T̈ = T̈_d + R(ω × ξ_e,dual − k_p T_e − k_v ξ_e,dual)
    F_uI = m_v (T̈ + g e3)                                   (eq:F_u in the inertial frame)

The quadrotor can only push along its body z, so, exactly as in the taut case, the desired attitude is
q_v^d = q_zd ⊗ q_t from F_uI and the desired yaw, thrust f = F_uI·(R e3), and the real part of the
law (eq:tau_u, gains k_pv.real, k_vv.real) is the attitude law of companion.control.attitude with the
analytic rate feed-forward of q_v^d (Ḟ ≈ m_v (j_d + e⃛), e⃛ from the designed error dynamics).
Departure: the term T_e × ω_d' of the dual twist error (position error × desired rate, second order)
is dropped, which breaks the loop F → q_v^d → ω_d → F.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from companion.algebra.quaternion import Quaternion
from companion.control.attitude import force_command
from companion.control.gains import DQGains
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3

__all__ = ["DQPoseController"]

_RAD2DEG = 180.0 / math.pi
_new = tuple.__new__
# only unpacks its receiver: works on plain (w, x, y, z) tuples (typed as such; no allocation)
_rot: Callable[[tuple[float, float, float, float], Vec3], Vec3] = Quaternion.rotate


class DQPoseController:
    """Slack-cable UAV pose tracker. Stateless."""

    name = "dq_pose"

    def __init__(self, params: CargoParams, gains: DQGains) -> None:
        self.params = params
        self.gains = gains
        self._mv = params.m_v_kg
        self._g = params.g_m_s2
        self._j = params.inertia_diag_kg_m2

    def reset(self) -> None:
        return None

    def translational_errors(
        self, state: CargoState, ref: Reference
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(T_e, ξ_e dual) in body axes: the dual parts of 2 ln q̂_e and of ξ̂_e (ω_d = 0)."""
        q = _new(Quaternion, tuple(state.uav_quat_wxyz))
        p, v = state.uav_pos_enu_m, state.uav_vel_enu_m_s
        pd, vd = ref.pos_enu_m, ref.vel_enu_m_s
        te = q.rotate_inverse((p[0] - pd[0], p[1] - pd[1], p[2] - pd[2]))
        se = q.rotate_inverse((v[0] - vd[0], v[1] - vd[1], v[2] - vd[2]))
        return te, se

    def update(self, state: CargoState, ref: Reference) -> Command:
        if ref.target != "uav":
            raise ValueError(f"DQPoseController needs a UAV reference, got target {ref.target!r}")
        mv = self._mv
        g = self._g
        kp = self.gains.k_pv.dual
        kv = self.gains.k_vv.dual
        quat = state.uav_quat_wxyz
        w, x, y, z = quat
        qc = (w, -x, -y, -z)
        p, v = state.uav_pos_enu_m, state.uav_vel_enu_m_s
        pd, vd, ad, jd = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3
        ex, ey, ez = p[0] - pd[0], p[1] - pd[1], p[2] - pd[2]
        vx, vy, vz = v[0] - vd[0], v[1] - vd[1], v[2] - vd[2]
        tex, tey, tez = _rot(qc, (ex, ey, ez))  # Rᵀ e
        sex, sey, sez = _rot(qc, (vx, vy, vz))
        wx, wy, wz = state.uav_omega_flu_rad_s
        # body-frame commanded change of the dual twist + cancellation of ω × v^b (−F̂ term)
        bx = (wy * sez - wz * sey) - kp[0] * tex - kv[0] * sex
        by = (wz * sex - wx * sez) - kp[1] * tey - kv[1] * sey
        bz = (wx * sey - wy * sex) - kp[2] * tez - kv[2] * sez
        cx, cy, cz = _rot(quat, (bx, by, bz))
        Fx = mv * (ad[0] + cx)
        Fy = mv * (ad[1] + cy)
        Fz = mv * (ad[2] + cz + g)
        force = (Fx, Fy, Fz)

        # analytic Ḟ for the rate feed-forward (designed error dynamics, inertial axes)
        e2x, e2y, e2z = -kp[0] * ex - kv[0] * vx, -kp[1] * ey - kv[1] * vy, -kp[2] * ez - kv[2] * vz
        dF = (
            mv * (jd[0] - kp[0] * vx - kv[0] * e2x),
            mv * (jd[1] - kp[1] * vy - kv[1] * e2y),
            mv * (jd[2] - kp[2] * vz - kv[2] * e2z),
        )
        q_d, thrust, rates, tau, th = force_command(
            self._j,
            quat,
            (wx, wy, wz),
            force,
            dF,
            ref.yaw_rad,
            ref.yaw_rate_rad_s,
            self.gains.k_pv.real,
            self.gains.k_vv.real,
        )
        debug = {
            "uav_pos_err_m": math.sqrt(ex * ex + ey * ey + ez * ez),
            "uav_vel_err_m_s": math.sqrt(vx * vx + vy * vy + vz * vz),
            "att_err_deg": math.sqrt(th[0] * th[0] + th[1] * th[1] + th[2] * th[2]) * _RAD2DEG,
            "force_x_n": Fx,
            "force_y_n": Fy,
            "force_z_n": Fz,
        }
        return Command(
            quat_wxyz=q_d,
            thrust_n=thrust,
            body_rate_ff_flu_rad_s=rates,
            torque_flu_nm=tau,
            debug=debug,
        )
