"""Twist kinematics and pose/twist errors on unit dual quaternions (the paper's eq:qdot, eq:twist).

After Wang 2013: ``q̂̇ = ½ q̂ ⊗ ξ̂ᵇ`` with the BODY twist ``ξ̂ᵇ = ωᵇ + ε vᵇ``, where ``ωᵇ`` is the
angular velocity in body axes and ``vᵇ = Rᵀ Ṫ`` is the velocity of the body origin expressed in
body axes. In the paper's notation ``Tᵇ = Rᵀ T`` (position in body axes) and
``vᵇ = Ṫᵇ + ωᵇ × Tᵇ``. The spatial twist is ``ξ̂ˢ = Ad_q̂ ξ̂ᵇ = ω + ε (Ṫ + T × ω)`` with
``q̂̇ = ½ ξ̂ˢ ⊗ q̂``.
"""

from __future__ import annotations

from collections.abc import Sequence

from companion.algebra.dual_quaternion import DualQuaternion
from companion.algebra.quaternion import Quaternion, Vec3, _new


def body_twist(
    quat: Sequence[float], omega_body: Sequence[float], vel_parent: Sequence[float]
) -> DualQuaternion:
    """The body twist ξ̂ᵇ = ωᵇ + ε Rᵀ Ṫ from the angular velocity in body axes and the
    velocity of the body origin in the parent frame."""
    q = quat if isinstance(quat, Quaternion) else Quaternion.from_seq(quat)
    vb = q.rotate_inverse(vel_parent)
    return DualQuaternion.from_vectors(omega_body, vb)


def twist_velocity_parent(q: DualQuaternion, xi_body: DualQuaternion) -> Vec3:
    """Ṫ = R vᵇ: the body origin's velocity in the parent frame from a body twist."""
    return q.rotation().rotate(xi_body.dual_vec)


def dq_derivative(q: DualQuaternion, xi_body: DualQuaternion) -> DualQuaternion:
    """q̂̇ = ½ q̂ ⊗ ξ̂ᵇ (paper's eq:qdot)."""
    return (q * xi_body) * 0.5


def integrate_body_twist(q: DualQuaternion, xi: DualQuaternion, dt: float) -> DualQuaternion:
    """Advance q̂ by a body twist ξ̂ᵇ held constant over dt: q̂ ⊗ exp(½ ξ̂ᵇ dt).

    Exact for a constant body twist (a screw motion) and the result stays a unit dual
    quaternion (up to rounding; it is re-normalised)."""
    h = 0.5 * float(dt)
    step = _new(DualQuaternion, tuple(a * h for a in xi)).exp()
    return (q * step).normalized()


def integrate_spatial_twist(q: DualQuaternion, xi_spatial: DualQuaternion, dt: float) -> DualQuaternion:
    """Advance q̂ by a spatial twist ξ̂ˢ held constant over dt: exp(½ ξ̂ˢ dt) ⊗ q̂."""
    h = 0.5 * float(dt)
    step = _new(DualQuaternion, tuple(a * h for a in xi_spatial)).exp()
    return (step * q).normalized()


def pose_error(q: DualQuaternion, q_d: DualQuaternion) -> DualQuaternion:
    """q̂_e = q̂_d* ⊗ q̂ (paper's eq:q_e): the pose of the body in the desired body frame."""
    return q_d.conj() * q


def twist_error(xi: DualQuaternion, xi_d: DualQuaternion, q_e: DualQuaternion) -> DualQuaternion:
    """ξ̂_e = ξ̂ − Ad_{q̂_e*} ξ̂_d (paper's eq:xi_e): the desired body twist moved into the
    current body frame, subtracted from the body twist."""
    return xi - q_e.conj().adjoint(xi_d)

