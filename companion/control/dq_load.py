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

import math

from companion.control.attitude import force_command
from companion.control.gains import DQGains
from companion.model.cargo import cable_state
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3

__all__ = ["DQLoadController", "unit_vector_derivatives"]

_RAD2DEG = 180.0 / math.pi


def unit_vector_derivatives(a: Vec3, da: Vec3, dda: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """(u, u̇, ü) of u = a/|a| given ȧ and ä (analytic): with n = |a|, ṅ = u·ȧ,
    u̇ = (ȧ − ṅ u)/n, ü = (ä − n̈ u − 2 ṅ u̇)/n, n̈ = u̇·ȧ + u·ä. |a| is floored at 1e-9."""
    Ax, Ay, Az = a
    dAx, dAy, dAz = da
    ddAx, ddAy, ddAz = dda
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
    return (ux, uy, uz), (dux, duy, duz), (ddux, dduy, dduz)


class DQLoadController:
    """Taut-cable load tracker. Stateless: `reset()` does nothing; `update` is a pure function."""

    name = "dq_load"

    def __init__(self, params: CargoParams, gains: DQGains) -> None:
        self.params = params
        self.gains = gains
        self._m = params.m_total_kg
        self._mvl = params.m_v_kg * params.cable_length_m
        self._g = params.g_m_s2
        self._j = params.inertia_diag_kg_m2
        self._force_ff = (0.0, 0.0, 0.0)

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        """A force added to the commanded UAV force before attitude, thrust and torque (an
        estimate of an external force on the UAV, cancelled; companion.control.estimation)."""
        self._force_ff = force_enu_n

    def reset(self) -> None:
        return None

    def update(self, state: CargoState, ref: Reference) -> Command:
        if ref.target != "load":
            raise ValueError(f"DQLoadController needs a load reference, got target {ref.target!r}")
        g = self._g
        m = self._m
        mvl = self._mvl
        kpd = self.gains.k_pl.dual
        kvd = self.gains.k_vl.dual
        kpr = self.gains.k_pl.real
        kvr = self.gains.k_vl.real

        q, dq, _dist = cable_state(
            state.uav_pos_enu_m, state.uav_vel_enu_m_s, state.load_pos_enu_m, state.load_vel_enu_m_s
        )
        qx, qy, qz = q
        dqx, dqy, dqz = dq

        # --- load position loop (dual part) -------------------------------------------------
        pl, vl = state.load_pos_enu_m, state.load_vel_enu_m_s
        pd, vd, ad = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2
        jd, sd = ref.jerk_enu_m_s3, ref.snap_enu_m_s4
        ex, ey, ez = pl[0] - pd[0], pl[1] - pd[1], pl[2] - pd[2]
        vx, vy, vz = vl[0] - vd[0], vl[1] - vd[1], vl[2] - vd[2]
        e2x = -kpd[0] * ex - kvd[0] * vx
        e2y = -kpd[1] * ey - kvd[1] * vy
        e2z = -kpd[2] * ez - kvd[2] * vz
        Ax, Ay, Az = ad[0] + e2x, ad[1] + e2y, ad[2] + e2z + g
        # error acceleration the along-cable force realises at the MEASURED cable direction
        # (taut model: T̈_l = (q_c·A) q_c − g e3); equals the designed one when q_c = q_c^d
        qA = qx * Ax + qy * Ay + qz * Az
        r2x, r2y, r2z = qA * qx - ad[0], qA * qy - ad[1], qA * qz - g - ad[2]
        e3x = -kpd[0] * vx - kvd[0] * r2x
        e3y = -kpd[1] * vy - kvd[1] * r2y
        e3z = -kpd[2] * vz - kvd[2] * r2z
        e4x = -kpd[0] * r2x - kvd[0] * e3x
        e4y = -kpd[1] * r2y - kvd[1] * e3y
        e4z = -kpd[2] * r2z - kvd[2] * e3z
        dAx, dAy, dAz = jd[0] + e3x, jd[1] + e3y, jd[2] + e3z
        ddAx, ddAy, ddAz = sd[0] + e4x, sd[1] + e4y, sd[2] + e4z

        # --- desired cable direction and its analytic derivatives --------------------------
        (ux, uy, uz), (dux, duy, duz), (ddux, dduy, dduz) = unit_vector_derivatives(
            (Ax, Ay, Az), (dAx, dAy, dAz), (ddAx, ddAy, ddAz)
        )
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
        tx = (awy * qz - awz * qy) + (wdy * dqz - wdz * dqy) - kpr[0] * cex - kvr[0] * dcex
        ty = (awz * qx - awx * qz) + (wdz * dqx - wdx * dqz) - kpr[1] * cey - kvr[1] * dcey
        tz = (awx * qy - awy * qx) + (wdx * dqy - wdy * dqx) - kpr[2] * cez - kvr[2] * dcez
        tq = tx * qx + ty * qy + tz * qz
        # --- force split ----------------------------------------------------------------------
        w2 = dqx * dqx + dqy * dqy + dqz * dqz
        f_par = m * qA - mvl * w2
        Fx = f_par * qx + mvl * (tx - tq * qx)
        Fy = f_par * qy + mvl * (ty - tq * qy)
        Fz = f_par * qz + mvl * (tz - tq * qz)
        ff = self._force_ff
        Fx, Fy, Fz = Fx + ff[0], Fy + ff[1], Fz + ff[2]
        force = (Fx, Fy, Fz)

        # --- attitude, thrust, rates, torque ----------------------------------------------------
        # Ḟ ≈ m Ȧ: the along-cable part's rate; the cable loop's own rate is left to feedback
        q_d, thrust, rates, tau, th = force_command(
            self._j,
            state.uav_quat_wxyz,
            state.uav_omega_flu_rad_s,
            force,
            (m * dAx, m * dAy, m * dAz),
            ref.yaw_rad,
            ref.yaw_rate_rad_s,
            self.gains.k_pv.real,
            self.gains.k_vv.real,
        )
        cos_err = max(-1.0, min(1.0, qu))
        debug = {
            "load_pos_err_m": math.sqrt(ex * ex + ey * ey + ez * ez),
            "cable_dir_err_deg": math.acos(cos_err) * _RAD2DEG,
            "swing_deg": math.acos(max(-1.0, min(1.0, qz))) * _RAD2DEG,
            "att_err_deg": math.sqrt(th[0] * th[0] + th[1] * th[1] + th[2] * th[2]) * _RAD2DEG,
            "qcd_x": ux,
            "qcd_y": uy,
            "qcd_z": uz,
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
