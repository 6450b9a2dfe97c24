"""companion.model.cargo against brute-force Newton computations (numpy linear solves, finite differences)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.algebra.quaternion import Quaternion
from companion.model.cargo import (
    body_twist,
    cable_state,
    hover_thrust_n,
    rigid_body_twist_derivative,
    rotate,
    rotate_inverse,
    slack_accelerations,
    swing_angle_rad,
    taut_accelerations,
    taut_uav_acceleration,
)
from companion.model.state import CargoParams

PARAMS = CargoParams()


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _newton_taut(p: CargoParams, q: np.ndarray, dq: np.ndarray, F: np.ndarray):
    """Two point masses + a massless rod of length l, tension t along q (load → UAV):
    m_v a_v = F − t q − m_v g e3, m_l a_l = t q − m_l g e3, and the second derivative of
    |T_v − T_l|² = l²: d·(a_v − a_l) + |ḋ|² = 0 with d = l q, ḋ = l q̇. Solved as one 7x7 system."""
    e3 = np.array([0.0, 0.0, 1.0])
    l, g = p.cable_length_m, p.g_m_s2
    M = np.zeros((7, 7))
    b = np.zeros(7)
    M[0:3, 0:3] = p.m_v_kg * np.eye(3)
    M[0:3, 6] = q
    b[0:3] = F - p.m_v_kg * g * e3
    M[3:6, 3:6] = p.m_l_kg * np.eye(3)
    M[3:6, 6] = -q
    b[3:6] = -p.m_l_kg * g * e3
    d = l * q
    M[6, 0:3] = d
    M[6, 3:6] = -d
    b[6] = -(l * l) * float(dq @ dq)
    x = np.linalg.solve(M, b)
    a_v, a_l, t = x[0:3], x[3:6], x[6]
    return a_v, a_l, (a_v - a_l) / l, t


@pytest.mark.parametrize("seed", range(20))
def test_taut_accelerations_match_newton(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = CargoParams(
        m_v_kg=rng.uniform(0.3, 2.0),
        m_l_kg=rng.uniform(0.01, 0.5),
        cable_length_m=rng.uniform(0.2, 2.0),
        g_m_s2=9.81,
    )
    q = _unit(rng)
    dq = rng.normal(size=3) * 2.0
    dq -= (dq @ q) * q  # tangent
    F = rng.normal(size=3) * 5.0 + np.array([0, 0, 8.0])
    a_v, a_l, ddq, t = _newton_taut(p, q, dq, F)
    acc_l, ddq_m, t_m = taut_accelerations(p, tuple(q), tuple(dq), tuple(F))
    np.testing.assert_allclose(acc_l, a_l, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ddq_m, ddq, rtol=0, atol=1e-9)
    assert t_m == pytest.approx(t, abs=1e-9)
    np.testing.assert_allclose(taut_uav_acceleration(p, tuple(q), tuple(dq), tuple(F)), a_v, atol=1e-9)
    # closed form of the tension (NOTES point 1)
    t_formula = p.m_l_kg / p.m_total_kg * (q @ F + p.m_v_kg * p.cable_length_m * (dq @ dq))
    assert t_m == pytest.approx(t_formula, abs=1e-12)


def test_taut_hover_and_sign_of_centripetal_term() -> None:
    p = PARAMS
    acc, ddq, t = taut_accelerations(p, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, hover_thrust_n(p)))
    np.testing.assert_allclose(acc, (0, 0, 0), atol=1e-12)
    np.testing.assert_allclose(ddq, (0, 0, 0), atol=1e-12)
    assert t == pytest.approx(p.m_l_kg * p.g_m_s2)
    # a swinging cable at the bottom of its arc pulls harder than the static weight
    _, _, t_swing = taut_accelerations(p, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, hover_thrust_n(p)))
    assert t_swing > t
    # pushing the UAV sideways (+x) turns the load→UAV vector towards +x
    _, ddq2, _ = taut_accelerations(p, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (1.0, 0.0, hover_thrust_n(p)))
    assert ddq2[0] > 0.0


def test_slack_accelerations() -> None:
    p = PARAMS
    acc_v, acc_l = slack_accelerations(p, (0.7, 0.0, p.m_v_kg * p.g_m_s2), load_on_ground=True)
    np.testing.assert_allclose(acc_v, (1.0, 0.0, 0.0), atol=1e-12)
    assert acc_l == (0.0, 0.0, 0.0)
    _, acc_l = slack_accelerations(p, (0.0, 0.0, 0.0), load_on_ground=False)
    assert acc_l == (0.0, 0.0, -p.g_m_s2)


def test_cable_state_rate_matches_finite_difference() -> None:
    rng = np.random.default_rng(3)
    tv, tl = rng.normal(size=3), rng.normal(size=3)
    vv, vl = rng.normal(size=3), rng.normal(size=3)
    h = 1e-6
    q0, dq, n = cable_state(tuple(tv), tuple(vv), tuple(tl), tuple(vl))
    q1, _, _ = cable_state(tuple(tv + h * vv), tuple(vv), tuple(tl + h * vl), tuple(vl))
    assert n == pytest.approx(np.linalg.norm(tv - tl))
    np.testing.assert_allclose((np.array(q1) - q0) / h, dq, atol=1e-5)
    assert swing_angle_rad((0.0, 0.0, 1.0)) == 0.0
    assert swing_angle_rad((1.0, 0.0, 0.0)) == pytest.approx(math.pi / 2)


def test_rotate_matches_rotation_matrix() -> None:
    rng = np.random.default_rng(5)
    q = Quaternion(*rng.normal(size=4)).normalized()
    R = np.array(q.to_rotation_matrix())
    v = rng.normal(size=3)
    np.testing.assert_allclose(rotate(tuple(q), tuple(v)), R @ v, atol=1e-12)
    np.testing.assert_allclose(rotate_inverse(tuple(q), tuple(v)), R.T @ v, atol=1e-12)


def test_rigid_body_twist_derivative_matches_finite_difference() -> None:
    """ξ̂ = ω + v^b ε evolves as the model says: integrate ω (body) and Ṫ exactly over h and
    difference the body twist."""
    rng = np.random.default_rng(11)
    p = PARAMS
    q = Quaternion(*rng.normal(size=4)).normalized()
    w = rng.normal(size=3)
    v = rng.normal(size=3)
    F = rng.normal(size=3) * 3.0
    tau = rng.normal(size=3) * 0.01
    dw, dvb = rigid_body_twist_derivative(
        p.m_v_kg, p.inertia_diag_kg_m2, p.g_m_s2, tuple(q), tuple(v), tuple(w), tuple(F), tuple(tau)
    )
    J = np.diag(p.inertia_diag_kg_m2)
    np.testing.assert_allclose(dw, np.linalg.solve(J, tau - np.cross(w, J @ w)), atol=1e-12)
    h = 1e-6
    q1 = q * Quaternion.from_rotation_vector(tuple(w * h))
    a = F / p.m_v_kg - np.array([0, 0, p.g_m_s2])
    _, vb0 = body_twist(tuple(q), tuple(v), tuple(w))
    _, vb1 = body_twist(tuple(q1), tuple(v + h * a), tuple(w))
    np.testing.assert_allclose((np.array(vb1) - vb0) / h, dvb, atol=1e-5)
