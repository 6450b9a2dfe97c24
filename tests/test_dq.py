"""Properties of companion.algebra: quaternion and dual-quaternion algebra, poses, twists, errors.

Independent references: rotation matrices from Rodrigues' formula in numpy, 4x4 homogeneous
matrices, velocity fields of rigid motions, closed-form screw motions and an RK4 integration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.algebra.dual_quaternion import DualQuaternion
from companion.algebra.quaternion import Quaternion
from companion.algebra.twist import (
    body_twist,
    dq_derivative,
    integrate_body_twist,
    integrate_spatial_twist,
    pose_error,
    twist_error,
    twist_velocity_parent,
)

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(coord, coord, coord)
axis = st.tuples(finite, finite, finite).filter(lambda a: math.hypot(*a) > 1e-3)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
unit_q = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: math.hypot(*q) > 1e-3)
    .map(lambda q: Quaternion(*q).normalized())
)
pose = st.builds(DualQuaternion.from_rotation_translation, unit_q, vec3)


def rodrigues(ax, th):
    n = np.asarray(ax, float) / np.linalg.norm(ax)
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def homog(R, t):
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def close(a, b, tol=1e-9):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), atol=tol, rtol=0)


def same_rotation(q1, q2, tol=1e-9):
    a = np.asarray(q1, float)
    b = np.asarray(q2, float)
    assert min(np.abs(a - b).max(), np.abs(a + b).max()) <= tol, (q1, q2)


# -- basics -------------------------------------------------------------------------------
def test_algebra_is_not_tuple_algebra():
    q = Quaternion(1, 2, 3, 4)
    assert q + q == Quaternion(2, 4, 6, 8)
    assert 2 * q == q * 2 == Quaternion(2, 4, 6, 8)
    assert q - q == Quaternion(0, 0, 0, 0)
    assert (q.w, q.x, q.y, q.z) == (1.0, 2.0, 3.0, 4.0)
    assert q.vec == (2.0, 3.0, 4.0) and q.as_tuple() == (1.0, 2.0, 3.0, 4.0)
    d = DualQuaternion(q, Quaternion(5, 6, 7, 8))
    assert len(d + d) == 8 and (d + d).dual == Quaternion(10, 12, 14, 16)
    assert (d * 0.5).real == Quaternion(0.5, 1, 1.5, 2)
    assert d.as_tuple() == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    with pytest.raises(TypeError):
        _ = q * "x"


def test_hamilton_units():
    i, j, k = Quaternion(0, 1, 0, 0), Quaternion(0, 0, 1, 0), Quaternion(0, 0, 0, 1)
    assert i * j == k and j * k == i and k * i == j
    assert i * i == j * j == k * k == Quaternion(-1, 0, 0, 0)
    assert i * j * k == Quaternion(-1, 0, 0, 0)


def test_dq_product_matches_definition():
    a = DualQuaternion(Quaternion(1, 2, 3, 4), Quaternion(-1, 0.5, 2, -3))
    b = DualQuaternion(Quaternion(0.3, -2, 1, 0.1), Quaternion(2, -1, 0.25, 4))
    p = a * b
    assert p.real == a.real * b.real
    close(p.dual, a.real * b.dual + a.dual * b.real, 1e-12)


@given(unit_q, unit_q)
def test_unit_norm_kept_under_product(q1, q2):
    assert abs((q1 * q2).norm() - 1.0) < 1e-12


@given(pose, pose)
def test_unit_dq_kept_under_product(a, b):
    n = (a * b).norm()
    assert abs(n[0] - 1.0) < 1e-12 and abs(n[1]) < 1e-9
    assert (a * b).is_unit()


@given(unit_q)
def test_q_times_conj_is_identity(q):
    close(q * q.conj(), Quaternion.identity(), 1e-12)
    close(q.conj() * q, Quaternion.identity(), 1e-12)


@given(pose)
def test_dq_times_conj_is_identity(a):
    close(a * a.conj(), DualQuaternion.identity(), 1e-9)
    close(a.conj() * a, DualQuaternion.identity(), 1e-9)
    close(a.inverse(), a.conj(), 1e-9)


@given(st.tuples(*[coord] * 8).filter(lambda v: math.hypot(*v[:4]) > 1e-2))
def test_general_inverse_and_normalize(v):
    a = DualQuaternion.from_seq(v)
    close(a * a.inverse(), DualQuaternion.identity(), 1e-7)
    u = a.normalized()
    assert u.is_unit(1e-9)
    r, d = u.real, u.dual
    assert abs(r.dot(d)) < 1e-9
    # dual-number norm: ‖a‖² = a a* (scalar)
    nr, nd = a.norm()
    sq = a * a.conj()
    close((sq[0], sq[4]), (nr * nr, 2 * nr * nd), 1e-7 * max(1.0, nr * nr))
    close(sq.real_vec + sq.dual_vec, (0,) * 6, 1e-7 * max(1.0, nr * nr))


def test_zero_errors():
    with pytest.raises(ValueError):
        Quaternion(0, 0, 0, 0).normalized()
    with pytest.raises(ValueError):
        DualQuaternion.zero().inverse()
    with pytest.raises(ValueError):
        Quaternion.from_two_vectors((0, 0, 0), (1, 0, 0))


# -- rotations ----------------------------------------------------------------------------
@given(axis, angle, vec3)
def test_rotate_matches_rodrigues(ax, th, v):
    q = Quaternion.from_axis_angle(ax, th)
    R = rodrigues(ax, th)
    close(q.rotate(v), R @ np.array(v), 1e-9)
    close(q.to_rotation_matrix(), R, 1e-12)
    close(q.rotate_inverse(v), R.T @ np.array(v), 1e-9)
    close(q.rotate(v), (q * Quaternion.from_vector(v) * q.conj()).vec, 1e-9)


@given(unit_q)
def test_matrix_round_trip(q):
    R = np.array(q.to_rotation_matrix())
    close(R @ R.T, np.eye(3), 1e-12)
    assert abs(np.linalg.det(R) - 1) < 1e-12
    same_rotation(Quaternion.from_rotation_matrix(R), q, 1e-12)
    assert Quaternion.from_rotation_matrix(R).w >= 0


def test_matrix_half_turns():
    for ax in [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -2, 3)]:
        R = rodrigues(ax, math.pi)
        q = Quaternion.from_rotation_matrix(R)
        close(q.to_rotation_matrix(), R, 1e-12)


@given(axis, st.floats(0.0, math.pi))
def test_axis_angle_round_trip(ax, th):
    q = Quaternion.from_axis_angle(ax, th)
    n, th2 = q.to_axis_angle()
    assert abs(th2 - th) < 1e-9
    if th > 1e-6:
        close(n, np.asarray(ax) / np.linalg.norm(ax), 1e-6)
    same_rotation(Quaternion.from_rotation_vector(q.to_rotation_vector()), q, 1e-12)


@given(
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi, math.pi),
)
def test_euler_round_trip(roll, pitch, yaw):
    q = Quaternion.from_euler_zyx(roll, pitch, yaw)
    R = rodrigues((0, 0, 1), yaw) @ rodrigues((0, 1, 0), pitch) @ rodrigues((1, 0, 0), roll)
    close(q.to_rotation_matrix(), R, 1e-12)
    r2, p2, y2 = q.to_euler_zyx()
    same_rotation(Quaternion.from_euler_zyx(r2, p2, y2), q, 1e-9)
    assert abs(p2 - pitch) < 1e-7
    assert abs(math.remainder(y2 - yaw, 2 * math.pi)) < 1e-6
    assert abs(math.remainder(r2 - roll, 2 * math.pi)) < 1e-6


def test_euler_hand_examples_and_gimbal_lock():
    q = Quaternion.from_euler_zyx(0, 0, math.pi / 2)
    close(q.rotate((1, 0, 0)), (0, 1, 0), 1e-15)
    q = Quaternion.from_euler_zyx(0, math.pi / 2, 0.4)
    r, p, y = q.to_euler_zyx()
    assert (r, p) == (0.0, math.pi / 2) and abs(y - 0.4) < 1e-12
    same_rotation(Quaternion.from_euler_zyx(r, p, y), q)
    q = Quaternion.from_euler_zyx(0.3, -math.pi / 2, 0.4)
    same_rotation(Quaternion.from_euler_zyx(*q.to_euler_zyx()), q, 1e-12)


@given(vec3.filter(lambda v: math.hypot(*v) > 1e-3), vec3.filter(lambda v: math.hypot(*v) > 1e-3))
def test_from_two_vectors(a, b):
    q = Quaternion.from_two_vectors(a, b)
    assert abs(q.norm() - 1) < 1e-12
    an, bn = np.array(a) / np.linalg.norm(a), np.array(b) / np.linalg.norm(b)
    close(q.rotate(an), bn, 1e-7)
    # shortest arc: rotation angle = angle between the vectors
    _, th = q.to_axis_angle()
    assert abs(th - math.acos(np.clip(an @ bn, -1, 1))) < 1e-6


@pytest.mark.parametrize("a", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, -2), (1, 2, 3), (-3, 1e-9, 0)])
def test_from_two_vectors_parallel_and_antiparallel(a):
    an = np.array(a, float) / np.linalg.norm(a)
    q = Quaternion.from_two_vectors(a, tuple(-x for x in a))
    close(q.rotate(an), -an, 1e-12)
    assert abs(q.to_axis_angle()[1] - math.pi) < 1e-12
    close(Quaternion.from_two_vectors(a, tuple(3 * x for x in a)), Quaternion.identity(), 1e-12)
    # nearly antiparallel
    b = -an + np.array([1e-9, -2e-9, 1e-9])
    close(Quaternion.from_two_vectors(a, b).rotate(an), b / np.linalg.norm(b), 1e-7)



@pytest.mark.parametrize("offset", [1e-4, 1e-6, 1e-9, 1e-12])
def test_from_two_vectors_close_to_antiparallel(offset):
    """b within `offset` of −a: a onto b to 1e-14 (hypothesis found a = (1, 0, 1e-6),
    b = (−1, 0, 0) missed by 1e-6 when 1 + a·b and a × b were taken directly)."""
    for a, b in (((1.0, 0.0, offset), (-1.0, 0.0, 0.0)), ((1.0, 2.0, 3.0), (-1.0, -2.0 + offset, -3.0)),
                 ((0.3, -0.4, 0.5), (-0.3 - offset, 0.4, -0.5 + offset))):
        an, bn = np.array(a) / np.linalg.norm(a), np.array(b) / np.linalg.norm(b)
        q = Quaternion.from_two_vectors(a, b)
        close(q.rotate(an), bn, 1e-14)
        assert abs(q.norm() - 1) < 1e-12

# -- quaternion log / exp --------------------------------------------------------------------
@given(axis, st.floats(0.0, 2 * math.pi))
def test_quat_log_exp(ax, th):
    q = Quaternion.from_axis_angle(ax, th)
    lg = q.log()
    close(lg.exp(), q, 1e-12)
    assert abs(lg.w) < 1e-12
    assert abs(lg.norm() - th / 2) < 1e-9


@pytest.mark.parametrize("th", [0.0, 1e-300, 1e-12, 1e-8, 1e-4, math.pi - 1e-8, math.pi, math.pi + 1e-8])
def test_quat_log_tiny_and_near_pi(th):
    ax = (0.6, 0.0, -0.8)
    q = Quaternion.from_axis_angle(ax, th)
    lg = q.log()
    close(lg, (0.0, 0.3 * th, 0.0, -0.4 * th), 1e-15)
    close(lg.exp(), q, 1e-15)


def test_quat_log_non_unit():
    q = Quaternion(2, 0, 0, 0)
    close(q.log(), (math.log(2), 0, 0, 0), 1e-15)
    q = Quaternion(1, 2, -1, 0.5)
    close(q.log().exp(), q, 1e-12)


# -- poses --------------------------------------------------------------------------------
@given(axis, angle, vec3, axis, angle, vec3)
def test_pose_composition_equals_homogeneous(ax1, th1, t1, ax2, th2, t2):
    A = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle(ax1, th1), t1)
    B = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle(ax2, th2), t2)
    M = homog(rodrigues(ax1, th1), t1) @ homog(rodrigues(ax2, th2), t2)
    C = A * B
    close(C.rotation().to_rotation_matrix(), M[:3, :3], 1e-12)
    close(C.translation(), M[:3, 3], 1e-9)
    close(C.to_matrix(), M, 1e-9)
    close(np.linalg.inv(M), DualQuaternion.to_matrix(C.conj()), 1e-9)
    same_rotation(DualQuaternion.from_matrix(M), C, 1e-9)


@given(axis, angle, vec3, vec3)
def test_transform_point(ax, th, t, p):
    q = Quaternion.from_axis_angle(ax, th)
    X = DualQuaternion.from_rotation_translation(q, t)
    expected = rodrigues(ax, th) @ np.array(p) + np.array(t)
    close(X.transform_point(p), expected, 1e-9)
    # the same as the sandwich of the point's dual quaternion 1 + ε p
    P = DualQuaternion.from_translation(p)
    close((X * P).translation(), expected, 1e-9)
    close(X.rotation(), q, 0)
    close(X.translation(), t, 1e-12)
    close(X.translation_body(), rodrigues(ax, th).T @ np.array(t), 1e-9)
    close(X.dual, 0.5 * (Quaternion.from_vector(t) * q), 1e-15)
    close(X.dual, 0.5 * (q * Quaternion.from_vector(X.translation_body())), 1e-9)


# -- dual quaternion log / exp ------------------------------------------------------------
@given(pose)
def test_dq_log_exp_round_trip(X):
    lg = X.log()
    assert lg[0] == 0.0 and lg[4] == 0.0
    assert math.hypot(*lg.real_vec) <= math.pi / 2 + 1e-15  # shortest way round
    close(lg.exp(), X.canonical(), 1e-9)
    if abs(X[0]) > 1e-9:  # at exactly π, +π n and −π n are both the shortest way
        close((-X).log(), lg, 1e-12)
    else:
        same_rotation((-X).log().exp(), X, 1e-9)


def test_dq_log_closed_forms():
    th, d = 1.1, 0.7
    # screw about z through the origin: rotation th about z with translation d along z
    X = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle((0, 0, 1), th), (0, 0, d))
    close(X.log(), (0, 0, 0, th / 2, 0, 0, 0, d / 2), 1e-15)
    # pure translation
    close(DualQuaternion.from_translation((1, -2, 3)).log(), (0, 0, 0, 0, 0, 0.5, -1, 1.5), 1e-15)
    # screw about the z axis through (1, 0, 0): the dual part of the log holds d/2 along the
    # axis and the moment part ½ th (c × n) with c = (1, 0, 0)
    q = Quaternion.from_axis_angle((0, 0, 1), th)
    c = np.array([1.0, 0, 0])
    t = c - np.array(q.rotate(c)) + np.array([0, 0, d])
    lg = DualQuaternion.from_rotation_translation(q, t).log()
    close(lg.real_vec, (0, 0, th / 2), 1e-15)
    close(lg.dual_vec, 0.5 * (th * np.cross(c, [0, 0, 1]) + np.array([0, 0, d])), 1e-12)


@pytest.mark.parametrize(
    "th",
    [
        0.0,
        1e-300,
        1e-12,
        1e-8,
        1e-5,
        1e-3,
        0.5,
        math.pi - 1e-3,
        math.pi - 1e-8,
        math.pi,
        math.pi + 1e-6,
        2 * math.pi - 1e-9,
    ],
)
def test_dq_log_tiny_and_near_pi(th):
    ax = np.array([1.0, -2.0, 2.0]) / 3.0
    t = (0.3, -1.2, 2.5)
    X = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle(ax, th), t)
    lg = X.log()
    # shortest way round: angles beyond π come back as 2π − θ about −n
    th_short = th if th <= math.pi else th - 2 * math.pi
    close(lg.real_vec, ax * th_short / 2, 1e-15)
    close(lg.exp(), X.canonical(), 1e-12)
    close(lg.exp().translation(), t, 1e-12)
    # a small rotation's log is close to the pure translation's
    if abs(th_short) < 1e-5:
        close(lg.dual_vec, np.array(t) / 2, 1e-4)


@pytest.mark.parametrize("d", [(0, 0, 0, 0), (0, 0.5, 0, 0), (0, 0.1, -0.2, 0.3)])
def test_dq_log_of_2pi_turn(d):
    X = DualQuaternion(Quaternion(-1, 0, 0, 0), Quaternion(*d))
    close(X.log(), DualQuaternion.from_vectors((0, 0, 0), tuple(-a for a in d[1:])), 1e-15)
    close(X.log().exp(), -X, 1e-15)
    close(Quaternion(-2, 0, 0, 0).log().exp(), (-2, 0, 0, 0), 1e-15)
    # non-unit: the dual-number log of the norm goes into the scalar parts
    Y = DualQuaternion(Quaternion(-1.5, 0, 0, 0), Quaternion(0.5, *d[1:]))
    close(Y.log().exp(), -Y, 1e-15)
    close(Y.log()[0], math.log(1.5), 1e-15)


@given(pose, st.floats(0.0, 1.0))
def test_power_interpolates_on_the_screw(X, s):
    Y = X.power(s)
    assert Y.is_unit(1e-9)
    close(X.power(1.0), X.canonical(), 1e-9)
    close(Y * X.power(1 - s), X.canonical(), 1e-8)


@given(pose)
def test_log_decoupled(X):
    lg = X.log_decoupled()
    close(lg.real_vec, X.rotation().log().vec, 1e-15)
    R = np.array(X.rotation().to_rotation_matrix())
    close(lg.dual_vec, 0.5 * R.T @ np.array(X.translation()), 1e-9)


# -- twists -------------------------------------------------------------------------------
@given(pose, vec3, vec3, vec3)
def test_adjoint_expresses_twist_in_other_frame(X, w_b, v_b, p_b):
    """A twist (ω, v) in frame B gives a point at p (B coords) the velocity v + ω × p. Ad_X moves
    it to frame A (X = pose of B in A): the same point, at R p + t in A, must get R (v + ω × p)."""
    xi_b = DualQuaternion.from_vectors(w_b, v_b)
    xi_a = X.adjoint(xi_b)
    assert abs(xi_a[0]) < 1e-9 and abs(xi_a[4]) < 1e-7
    R = np.array(X.rotation().to_rotation_matrix())
    p_a = np.array(X.transform_point(p_b))
    vel_a = np.array(xi_a.dual_vec) + np.cross(xi_a.real_vec, p_a)
    close(vel_a, R @ (np.array(v_b) + np.cross(w_b, p_b)), 1e-7)
    close(xi_a.real_vec, R @ np.array(w_b), 1e-9)
    # back again with the conjugate, and equal to the explicit sandwich
    close(X.conj().adjoint(xi_a), xi_b, 1e-7)
    close(xi_a, X * xi_b * X.conj(), 1e-12)


def _motion(t):
    """A smooth test motion: pose and its exact velocities."""
    yaw, pitch = 0.7 * t + 0.2 * t * t, 0.3 * math.sin(t)
    q = Quaternion.from_euler_zyx(0.1, pitch, yaw)
    pos = (math.cos(t), 2 * math.sin(0.5 * t), 0.3 * t * t)
    return DualQuaternion.from_rotation_translation(q, pos)


def test_qdot_is_half_q_body_twist():
    t, h = 0.8, 1e-6
    Xm, X0, Xp = _motion(t - h), _motion(t), _motion(t + h)
    qdot = (Xp - Xm) * (1 / (2 * h))
    # recover ω^b from the rotation and Ṫ from the translation, independently of dq_derivative
    rdot = (Xp.rotation() - Xm.rotation()) * (1 / (2 * h))
    w_b = (X0.rotation().conj() * rdot * 2.0).vec
    v = (np.array(Xp.translation()) - np.array(Xm.translation())) / (2 * h)
    xi_b = body_twist(X0.rotation(), w_b, v)
    close(dq_derivative(X0, xi_b), qdot, 1e-7)
    # the paper's dual part ω^b × T^b + Ṫ^b equals R^T Ṫ
    Tb = lambda X: np.array(X.translation_body())  # noqa: E731
    Tb_dot = (Tb(Xp) - Tb(Xm)) / (2 * h)
    close(xi_b.dual_vec, np.cross(w_b, Tb(X0)) + Tb_dot, 1e-7)
    # spatial twist: q̇ = ½ ξ^s ⊗ q with ξ^s = Ad_q ξ^b
    close((X0.adjoint(xi_b) * X0) * 0.5, qdot, 1e-7)


@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.1, 1.0])
def test_constant_body_twist_is_a_helix(dt):
    w, vx, vz = 0.5, 1.0, 0.2
    X0 = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle((1, 1, 0), 0.4), (1, 2, 3))
    xi = DualQuaternion.from_vectors((0, 0, w), (vx, 0, vz))
    n = round(4.0 / dt)
    X = X0
    for _ in range(n):
        X = integrate_body_twist(X, xi, dt)
    T = n * dt
    local = DualQuaternion.from_rotation_translation(
        Quaternion.from_axis_angle((0, 0, 1), w * T),
        (vx / w * math.sin(w * T), vx / w * (1 - math.cos(w * T)), vz * T),
    )
    close(X, X0 * local, 1e-9)
    assert X.is_unit(1e-12)


@given(vec3, vec3, pose)
@settings(max_examples=25)
def test_constant_twist_exact_vs_rk4(w_b, v_b, X0):
    w_b = tuple(0.3 * a for a in w_b)
    xi = DualQuaternion.from_vectors(w_b, v_b)
    T = 1.0
    exact = integrate_body_twist(X0, xi, T)
    X, n = X0, 400
    h = T / n
    for _ in range(n):
        k1 = dq_derivative(X, xi)
        k2 = dq_derivative(X + k1 * (h / 2), xi)
        k3 = dq_derivative(X + k2 * (h / 2), xi)
        k4 = dq_derivative(X + k3 * h, xi)
        X = X + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6)
    close(exact, X, 1e-7)
    # the same motion as a spatial twist
    close(integrate_spatial_twist(X0, X0.adjoint(xi), T), exact, 1e-7)


# -- errors -------------------------------------------------------------------------------
@given(pose, pose)
def test_pose_error(X, Xd):
    E = pose_error(X, Xd)
    close(Xd * E, X, 1e-9)
    close(pose_error(X, X), DualQuaternion.identity(), 1e-9)


def test_twist_error_zero_for_rigid_follower():
    """A body rigidly attached to the desired frame (X = X_d ⊗ E, E constant) has ξ = Ad_{E*} ξ_d,
    so ξ_e = 0; a body at rest under a moving desired frame has ξ_e = −Ad_{E*} ξ_d."""
    E = DualQuaternion.from_rotation_translation(Quaternion.from_axis_angle((1, 2, 0), 0.5), (0.1, -0.2, 0.3))
    t, h = 1.3, 1e-6

    def body_xi(f):
        Xdot = (f(t + h) - f(t - h)) * (1 / (2 * h))
        return f(t).conj() * Xdot * 2.0  # ξ^b = 2 X* Ẋ

    xi_d = body_xi(_motion)
    xi = body_xi(lambda s: _motion(s) * E)
    X = _motion(t) * E
    q_e = pose_error(X, _motion(t))
    close(q_e, E, 1e-9)
    err = twist_error(xi, xi_d, q_e)
    close(err, DualQuaternion.zero(), 1e-7)
    close(twist_error(DualQuaternion.zero(), xi_d, q_e), -(E.conj().adjoint(xi_d)), 1e-12)


@given(pose, st.tuples(*[coord] * 8))
def test_adjoint_closed_form_equals_sandwich(X, r):
    """The closed-form adjoint equals q ⊗ r ⊗ q* for a unit q and any r (scalar parts too)."""
    R = DualQuaternion.from_seq(r)
    close(X.adjoint(R), X * R * X.conj(), 1e-8)


# -- docs/conventions.md §5.1: the taut-cable equations with q_c from the load to the UAV ------
@given(
    st.tuples(finite, finite, finite).filter(lambda v: math.hypot(*v) > 0.1),
    st.tuples(finite, finite, finite),
    st.tuples(coord, coord, coord),
    st.tuples(finite, finite, finite),
)
def test_taut_cable_equations_match_newton_with_constraint(qc_raw, qdot_raw, F, vl):
    """Solve Newton for the two point masses plus the cable's second-derivative constraint as one
    linear system (unknowns T̈_v, T̈_l, tension) and compare with the closed forms (T), (L), (C)."""
    m_v, m_l, l, g = 0.7, 0.05, 0.3, 9.81
    m = m_v + m_l
    qc = np.array(qc_raw) / np.linalg.norm(qc_raw)
    qdot = np.array(qdot_raw) - (np.array(qdot_raw) @ qc) * qc  # tangent: q_c · q̇_c = 0
    F = np.array(F)
    e3 = np.array([0.0, 0.0, 1.0])
    d, ddot = l * qc, l * qdot  # T_v − T_l and its rate
    # rows: m_v T̈_v + t q_c = F − m_v g e3 ; m_l T̈_l − t q_c = −m_l g e3 ;
    #       d · (T̈_v − T̈_l) = −|ḋ|²   (from d/dt² |d|² = 0)
    A = np.zeros((7, 7))
    b = np.zeros(7)
    A[0:3, 0:3] = m_v * np.eye(3)
    A[0:3, 6] = qc
    b[0:3] = F - m_v * g * e3
    A[3:6, 3:6] = m_l * np.eye(3)
    A[3:6, 6] = -qc
    b[3:6] = -m_l * g * e3
    A[6, 0:3] = d
    A[6, 3:6] = -d
    b[6] = -ddot @ ddot
    x = np.linalg.solve(A, b)
    acc_v, acc_l, tension = x[0:3], x[3:6], x[6]
    qdd = (acc_v - acc_l) / l
    q2 = qdot @ qdot
    close(tension, m_l / m * (qc @ F + m_v * l * q2), 1e-9)  # (T)
    close(m * (acc_l + g * e3), (qc @ F + m_v * l * q2) * qc, 1e-8)  # (L)
    close(m_v * l * (qdd + q2 * qc), F - (qc @ F) * qc, 1e-8)  # (C)
    close(m_v * l * (qdd + q2 * qc), -np.cross(qc, np.cross(qc, F)), 1e-8)


def test_demo_prints_and_returns_zero(capsys):
    """`companion demo` (called through its own parser so other subcommands cannot break it)."""
    import argparse

    from companion.commands import demo

    parser = argparse.ArgumentParser(prog="companion demo")
    demo.configure(parser)
    assert demo.run(parser.parse_args(["--digits", "3"])) == 0
    out = capsys.readouterr().out
    assert "max |(A⊗B) - (M_A·M_B)| over the 4x4 matrices = " in out
    assert "R p + t = (-1.000, +1.000, +3.000)" in out
    assert "roll 5.00, pitch 10.00 (nose up, FRD), yaw 90.00 deg" in out
    assert "position 1 m east, 2 m north, 3 m up = NED (+2.0, +1.0, -3.0)" in out
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--digits", "0"])
    assert exc.value.code == 2
    assert "--digits: expected an integer 1..15, got 0" in capsys.readouterr().err


def test_pickle_copy_and_numpy_scalars():
    import copy
    import pickle

    q = Quaternion(0.5, -0.5, 0.5, 0.5)
    X = DualQuaternion.from_rotation_translation(q, (1, 2, 3))
    for obj in (q, X):
        for clone in (pickle.loads(pickle.dumps(obj)), copy.copy(obj), copy.deepcopy(obj)):
            assert clone == obj and type(clone) is type(obj)
    # numpy scalars scale (either side) and give our types back, never a 4- or 8-array
    for s in (np.float64(2.0), np.int64(2), np.float32(2.0)):
        assert type(s * q) is Quaternion and s * q == q * s == Quaternion(1, -1, 1, 1)
        assert type(s * X) is DualQuaternion and s * X == X * s == X * 2.0
    with pytest.raises(TypeError):
        _ = np.ones(4) * q
    # numpy inputs are accepted where sequences are
    Y = DualQuaternion.from_rotation_translation(np.array(q), np.array([1.0, 2.0, 3.0]))
    assert Y == X and all(type(a) is float for a in Y)
    assert np.asarray(X).shape == (8,)


def test_small_helpers():
    q = Quaternion.from_axis_angle((0, 0, 1), 0.5)
    p = Quaternion.from_axis_angle((0, 0, 1), -0.25)
    assert abs(q.angle_to(p) - 0.75) < 1e-12 and abs(q.angle_to(-p) - 0.75) < 1e-12
    assert q / 2.0 == q * 0.5
    X = DualQuaternion.from_rotation_translation(q, (1, 2, 3))
    close(X.transform_vector((1, 0, 0)), (math.cos(0.5), math.sin(0.5), 0), 1e-15)
    xi = body_twist(q, (0, 0, 0.1), (0.3, -0.2, 0.5))
    close(twist_velocity_parent(X, xi), (0.3, -0.2, 0.5), 1e-15)
    close(Quaternion.from_rotation_vector((0, 0, 0.5)), q, 1e-15)
