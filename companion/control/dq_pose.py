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

import numpy as np

from companion.algebra.quaternion import Quaternion
from companion.control.base import CommandParts, DebugEntries, EstimateArrays, with_estimate
from companion.control.gains import DQGains
from companion.control.kernels import dq_pose_est_k, dq_pose_k
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3

__all__ = ["DQPoseController"]

# The law is the compiled kernel companion.control.kernels.dq_pose_k (under integral action
# dq_pose_est_k, the estimate's step and the law in one call); this class holds its constants
# and turns the kernel's flat floats into a Command.

_new = tuple.__new__


class DQPoseController:
    """Slack-cable UAV pose tracker. Stateless."""

    name = "dq_pose"
    fused_target = "uav"  # update_estimated flies UAV references

    def __init__(self, params: CargoParams, gains: DQGains) -> None:
        self.params = params
        self.gains = gains
        g = gains
        # the kernel's constants (layout: companion.control.kernels docstring)
        self._c = np.array(
            (params.m_v_kg, params.g_m_s2, *params.inertia_diag_kg_m2, *g.k_pv.dual, *g.k_vv.dual,
             *g.k_pv.real, *g.k_vv.real),
            dtype=np.float64,
        )

    @property
    def kernel_constants(self) -> np.ndarray:
        """The law's constants as its kernels take them (what a compiled caller passes)."""
        return self._c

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
        o = dq_pose_k(self._c, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.uav_quat_wxyz,
                      *state.uav_omega_flu_rad_s, *ref.pos_enu_m, *ref.vel_enu_m_s, *ref.acc_enu_m_s2,
                      *ref.jerk_enu_m_s3, ref.yaw_rad, ref.yaw_rate_rad_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return Command((o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), _debug(o))

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command:
        """`update` under integral action, one compiled call (companion.control.base.FusesEstimate;
        the UAV's estimate is never cancelled at the UAV: `at_uav` is not used)."""
        f = ref if flown is None else flown
        if f.target != "uav":
            raise ValueError(f"DQPoseController needs a UAV reference, got target {f.target!r}")
        o = dq_pose_est_k(self._c, *est, state.t_s, *ref.pos_enu_m, *ref.vel_enu_m_s, *state.uav_pos_enu_m,
                          *state.uav_vel_enu_m_s, *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s,
                          *f.pos_enu_m, *f.vel_enu_m_s, *f.acc_enu_m_s2, *f.jerk_enu_m_s3, f.yaw_rad,
                          f.yaw_rate_rad_s)
        debug = with_estimate(_debug(o), extra, o[17], o[18], o[19])
        return Command((o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), debug)

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts:
        """The fields of `update`'s Command, with the offsets added to the reference's
        acceleration and jerk (the law does not use the snap)."""
        if ref.target != "uav":
            raise ValueError(f"DQPoseController needs a UAV reference, got target {ref.target!r}")
        o = dq_pose_k(self._c, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.uav_quat_wxyz,
                      *state.uav_omega_flu_rad_s, *ref.pos_enu_m, *ref.vel_enu_m_s, *ref.acc_enu_m_s2,
                      *ref.jerk_enu_m_s3, ref.yaw_rad, ref.yaw_rate_rad_s, *acc_off, *jerk_off)
        return (o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), _debug(o)


def _debug(o: tuple[float, ...]) -> dict[str, float]:
    """The debug values of dq_pose_k's (or dq_pose_est_k's) output, a fresh dict."""
    return {"uav_pos_err_m": o[11], "uav_vel_err_m_s": o[12], "att_err_deg": o[13],
            "force_x_n": o[14], "force_y_n": o[15], "force_z_n": o[16]}
