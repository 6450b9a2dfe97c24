"""The dual-quaternion load controller for a taut cable (paper eq:dual_q_le … eq:qvd), corrected.

Pure core, plain floats. Derivation and signs: docs/control.md. In short (q_c from the load to the
UAV, ENU, gravity −g e3, m = m_v + m_l):

* Load errors as a dual vector quaternion q̂_le = q_ce + T_le ε, ξ̂_le = q̇_ce + Ṫ_le ε with
  T_le = T_l − T_l^d, q_ce = q_c × (q_c × q_c^d), q̇_ce = q̇_c − (q_c^d × q̇_c^d) × q_c.
* Dual part (load position, gains k_pl.dual, k_vl.dual): designed error dynamics
  ë = −k_p e − k_v ė, so the desired load acceleration is a_c = ä_d + ë and
  A = a_c + g e3,  q_c^d = A/|A|                                          (eq:q_cd)
  with Ȧ = j_d + e⃛, Ä = s_d + e⁗ computed analytically from the reference's jerk and snap and the
  error dynamics (e⃛ = −k_p ė − k_v ë_r, e⁗ = −k_p ë_r − k_v e⃛), where ë_r = (q_c·A) q_c − g e3 − ä_d
  is the error acceleration the along-cable force actually produces at the measured q_c (taut
  model): q̇_c^d and q̈_c^d are fed forward, never differenced. (Using the designed ë instead
  creates a false equilibrium: a large rate feed-forward that holds the UAV level.)
* Along the cable (from the load-position loop):  (q_c·F) = m q_c·A − m_v l |q̇_c|²
  so that m(T̈_l + g e3) = (q_c·A) q_c (corrected eq:F_u dot).
* Across the cable (from the cable-direction loop, gains k_pl.real, k_vl.real):
  F_⊥ = m_v l (I − q_c q_cᵀ)(ω̇_d × q_c + ω_d × q̇_c − k_p q_ce − k_v q̇_ce),  ω_d = q_c^d × q̇_c^d
  (corrected eq:F_u cross: the paper's eq:F_uI feeds q_ce back with the wrong sign).
* F_uI = F_∥ + F_⊥ → q_v^d = q_zd ⊗ q_t (companion.control.attitude), thrust f = F_uI·(R e3)
  (clamped ≥ 0), body-rate feed-forward from Ḟ ≈ m Ȧ, torque from the attitude law
  (eq:drone controller, gains k_pv.real, k_vv.real).
"""

from __future__ import annotations

import numpy as np

from companion.control.base import CommandParts, DebugEntries, EstimateArrays, with_estimate
from companion.control.gains import DQGains
from companion.control.kernels import dq_load_est_k, dq_load_k, unit_vector_derivatives_k
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3

__all__ = ["DQLoadController", "unit_vector_derivatives"]

# The law is the compiled kernel companion.control.kernels.dq_load_k (under integral action
# dq_load_est_k, the estimate's step and the law in one call); this class holds its constants
# and feed-forward and turns the kernel's flat floats into a Command.


def unit_vector_derivatives(a: Vec3, da: Vec3, dda: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """(u, u̇, ü) of u = a/|a| given ȧ and ä (analytic): with n = |a|, ṅ = u·ȧ,
    u̇ = (ȧ − ṅ u)/n, ü = (ä − n̈ u − 2 ṅ u̇)/n, n̈ = u̇·ȧ + u·ä. |a| is floored at 1e-9."""
    o = unit_vector_derivatives_k(float(a[0]), float(a[1]), float(a[2]), float(da[0]), float(da[1]),
                                  float(da[2]), float(dda[0]), float(dda[1]), float(dda[2]))
    return (o[0], o[1], o[2]), (o[3], o[4], o[5]), (o[6], o[7], o[8])


class DQLoadController:
    """Taut-cable load tracker. Stateless: `reset()` does nothing; `update` is a pure function."""

    name = "dq_load"
    fused_target = "load"  # update_estimated flies load references

    def __init__(self, params: CargoParams, gains: DQGains) -> None:
        self.params = params
        self.gains = gains
        g = gains
        # the kernel's constants (layout: companion.control.kernels docstring)
        self._c = np.array(
            (params.m_total_kg, params.m_v_kg * params.cable_length_m, params.g_m_s2,
             *params.inertia_diag_kg_m2, *g.k_pl.dual, *g.k_vl.dual, *g.k_pl.real, *g.k_vl.real,
             *g.k_pv.real, *g.k_vv.real),
            dtype=np.float64,
        )
        self._force_ff = (0.0, 0.0, 0.0)

    @property
    def kernel_constants(self) -> np.ndarray:
        """The law's constants as its kernels take them (what a compiled caller passes)."""
        return self._c

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        """A force added to the commanded UAV force before attitude, thrust and torque (an
        estimate of an external force on the UAV, cancelled; companion.control.estimation)."""
        self._force_ff = force_enu_n

    def reset(self) -> None:
        return None

    def update(self, state: CargoState, ref: Reference) -> Command:
        if ref.target != "load":
            raise ValueError(f"DQLoadController needs a load reference, got target {ref.target!r}")
        o = dq_load_k(self._c, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.load_pos_enu_m,
                      *state.load_vel_enu_m_s, *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s,
                      *ref.pos_enu_m, *ref.vel_enu_m_s, *ref.acc_enu_m_s2, *ref.jerk_enu_m_s3,
                      *ref.snap_enu_m_s4, ref.yaw_rad, ref.yaw_rate_rad_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                      0.0, 0.0, 0.0, *self._force_ff)
        return Command((o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), _debug(o))

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command:
        """`update` under integral action, one compiled call (companion.control.base.FusesEstimate)."""
        f = ref if flown is None else flown
        if f.target != "load":
            raise ValueError(f"DQLoadController needs a load reference, got target {f.target!r}")
        o = dq_load_est_k(self._c, *est, at_uav, state.t_s, *ref.pos_enu_m, *ref.vel_enu_m_s,
                          *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.load_pos_enu_m,
                          *state.load_vel_enu_m_s, *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s,
                          *f.pos_enu_m, *f.vel_enu_m_s, *f.acc_enu_m_s2, *f.jerk_enu_m_s3, *f.snap_enu_m_s4,
                          f.yaw_rad, f.yaw_rate_rad_s)
        debug = with_estimate(_debug(o), extra, o[21], o[22], o[23])
        return Command((o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), debug)

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts:
        """The fields of `update`'s Command, with the offsets added to the reference's
        acceleration, jerk and snap."""
        if ref.target != "load":
            raise ValueError(f"DQLoadController needs a load reference, got target {ref.target!r}")
        o = dq_load_k(self._c, *state.uav_pos_enu_m, *state.uav_vel_enu_m_s, *state.load_pos_enu_m,
                      *state.load_vel_enu_m_s,
                      *state.uav_quat_wxyz, *state.uav_omega_flu_rad_s, *ref.pos_enu_m, *ref.vel_enu_m_s,
                      *ref.acc_enu_m_s2, *ref.jerk_enu_m_s3, *ref.snap_enu_m_s4, ref.yaw_rad,
                      ref.yaw_rate_rad_s, *acc_off, *jerk_off, *snap_off, *self._force_ff)
        return (o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), _debug(o)


def _debug(o: tuple[float, ...]) -> dict[str, float]:
    """The debug values of dq_load_k's (or dq_load_est_k's) output, a fresh dict."""
    return {"load_pos_err_m": o[11], "cable_dir_err_deg": o[12], "swing_deg": o[13], "att_err_deg": o[14],
            "qcd_x": o[15], "qcd_y": o[16], "qcd_z": o[17], "force_x_n": o[18], "force_y_n": o[19],
            "force_z_n": o[20]}
