"""Thrust-vector → attitude extraction, its analytic body-rate feed-forward, and the UAV attitude law.

Pure core, plain floats. Shared by the DQ pose (slack) and load (taut) controllers.

Extraction (paper eq:qvd with NOTES point 3 and any yaw): q_v^d = q_zd ⊗ q_t, where q_zd is the
rotation by the desired yaw ψ about e3 and q_t is the shortest arc from the body z axis b = e3 to
the desired force expressed in the yawed frame, f' = q_zd* ⊗ F_uI ⊗ q_zd. Then
R(q_v^d) e3 = R_z(ψ) f'/|f'| = F_uI/|F_uI| exactly for every ψ (the paper's q_t, built from F_uI
itself, only points the thrust right when ψ = 0). q_t's axis is horizontal, so ψ is the twist
angle of a twist–swing decomposition of q_v^d about e3 (equal to the ZYX yaw when level).

Attitude law (paper eq:drone controller / eq:tau_u, real part of eq:control zero):
  q_e = q_d* ⊗ q, θ_e = rotation vector of q_e (shortest way), ω_d' = R_eᵀ ω_d, ω_e = ω − ω_d',
  τ = J (−k_p θ_e − k_v ω_e − ω × ω_d' + R_eᵀ ω̇_d) + ω × J ω
which is −J(k_p θ_e + k_v ω_e + a_v) with a_v = −J⁻¹ ω × Jω plus the E_{q_e*} ξ_d feed-forward
(its real part d/dt(R_eᵀ ω_d) = R_eᵀ ω̇_d − ω × ω_d'). Closed loop: θ̈_e ≈ −k_p θ_e − k_v θ̇_e.
"""

from __future__ import annotations

from companion.algebra.quaternion import Quaternion
from companion.control.kernels import (
    attitude_error_k,
    attitude_torque_k,
    body_rates_k,
    force_command_k,
    force_to_attitude_k,
)
from companion.model.state import QuatWXYZ, Vec3

__all__ = ["attitude_error", "attitude_torque", "body_rates_from_force", "force_command", "force_to_attitude"]

# The formulas are the compiled kernels of companion.control.kernels; these functions take and
# give the project's tuples (the controllers call the kernels directly, on flat floats).

_new = tuple.__new__


def force_to_attitude(force_enu_n: Vec3, yaw_rad: float) -> tuple[Quaternion, Quaternion, Vec3]:
    """(q_v^d, q_t, u): the desired attitude, its swing part and u = f'/|f'| (the desired thrust
    direction in the yawed frame). A zero force gives a level attitude with the desired yaw."""
    o = force_to_attitude_k(float(force_enu_n[0]), float(force_enu_n[1]), float(force_enu_n[2]),
                            float(yaw_rad))
    return _new(Quaternion, o[0:4]), _new(Quaternion, o[4:8]), (o[8], o[9], o[10])


def body_rates_from_force(
    force_enu_n: Vec3, dforce_enu_n_s: Vec3, yaw_rad: float, yaw_rate_rad_s: float
) -> Vec3:
    """Body angular velocity (FLU) of q_v^d(t) = force_to_attitude(F(t), ψ(t)) given Ḟ and ψ̇.

    Analytic: with u = f'/|f'|, u̇ = (I − u uᵀ) ḟ'/|f'| and ḟ' = R_zᵀ Ḟ − ψ̇ e3 × f', the swing's
    angular velocity (yawed frame) is ω_t = u × u̇ − (u_x u̇_y − u_y u̇_x)/(1 + u_z) u, and the body
    rate is R_tᵀ(ψ̇ e3 + ω_t)."""
    f, df = force_enu_n, dforce_enu_n_s
    return body_rates_k(float(f[0]), float(f[1]), float(f[2]), float(df[0]), float(df[1]), float(df[2]),
                        float(yaw_rad), float(yaw_rate_rad_s))


def attitude_error(quat_wxyz: QuatWXYZ, quat_d: QuatWXYZ) -> tuple[Vec3, Quaternion]:
    """(θ_e, q_e): q_e = q_d* ⊗ q on the w ≥ 0 hemisphere and its rotation vector (body frame)."""
    q, d = quat_wxyz, quat_d
    o = attitude_error_k(float(q[0]), float(q[1]), float(q[2]), float(q[3]),
                         float(d[0]), float(d[1]), float(d[2]), float(d[3]))
    return (o[0], o[1], o[2]), _new(Quaternion, o[3:7])


def _f3(v: Vec3) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def attitude_torque(
    inertia_diag_kg_m2: Vec3,
    quat_wxyz: QuatWXYZ,
    omega_flu_rad_s: Vec3,
    quat_d: QuatWXYZ,
    omega_d_flu_rad_s: Vec3,
    k_p: Vec3,
    k_v: Vec3,
    domega_d_flu_rad_s2: Vec3 = (0.0, 0.0, 0.0),
) -> tuple[Vec3, Vec3]:
    """(τ [N m, FLU], θ_e [rad]) of the attitude law in the module docstring."""
    q, d = quat_wxyz, quat_d
    o = attitude_torque_k(*_f3(inertia_diag_kg_m2), float(q[0]), float(q[1]), float(q[2]), float(q[3]),
                          *_f3(omega_flu_rad_s), float(d[0]), float(d[1]), float(d[2]), float(d[3]),
                          *_f3(omega_d_flu_rad_s), *_f3(k_p), *_f3(k_v), *_f3(domega_d_flu_rad_s2))
    return (o[0], o[1], o[2]), (o[3], o[4], o[5])


def force_command(
    inertia_diag_kg_m2: Vec3,
    quat_wxyz: QuatWXYZ,
    omega_flu_rad_s: Vec3,
    force_enu_n: Vec3,
    dforce_enu_n_s: Vec3,
    yaw_rad: float,
    yaw_rate_rad_s: float,
    k_p: Vec3,
    k_v: Vec3,
) -> tuple[QuatWXYZ, float, Vec3, Vec3, Vec3]:
    """(q_d, thrust [N], ω_d [rad/s, FLU], τ [N m, FLU], θ_e [rad]) for a desired UAV force: the
    attitude that points the thrust along it, the thrust F·R(q) e3 along the current body z axis
    (clipped at zero), the rate feed-forward from Ḟ, and the attitude law's torque."""
    q = quat_wxyz
    o = force_command_k(*_f3(inertia_diag_kg_m2), float(q[0]), float(q[1]), float(q[2]), float(q[3]),
                        *_f3(omega_flu_rad_s), *_f3(force_enu_n), *_f3(dforce_enu_n_s), float(yaw_rad),
                        float(yaw_rate_rad_s), *_f3(k_p), *_f3(k_v))
    return (o[0], o[1], o[2], o[3]), o[4], (o[5], o[6], o[7]), (o[8], o[9], o[10]), (o[11], o[12], o[13])
