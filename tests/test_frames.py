"""companion.algebra.frames: ENU↔NED, FLU↔FRD for vectors and attitude quaternions."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from companion.algebra.frames import (
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from companion.algebra.quaternion import Quaternion

coord = st.floats(-100.0, 100.0, allow_nan=False)
vec3 = st.tuples(coord, coord, coord)
finite = st.floats(-1.0, 1.0, allow_nan=False)
unit_q = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: math.hypot(*q) > 1e-3)
    .map(lambda q: Quaternion(*q).normalized())
)
S = math.sqrt(0.5)


def close(a, b, tol=1e-12):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), atol=tol, rtol=0)


def same_rotation(q1, q2, tol=1e-12):
    a, b = np.asarray(q1, float), np.asarray(q2, float)
    assert min(np.abs(a - b).max(), np.abs(a + b).max()) <= tol, (q1, q2)


def test_vector_hand_examples():
    # 1 m east, 2 m north, 3 m up  =  2 m north, 1 m east, 3 m down... up
    assert enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    # gravity: down in ENU is +z in NED
    assert enu_to_ned((0.0, 0.0, -9.81)) == (0.0, 0.0, 9.81)
    # 1 forward, 2 left, 3 up  =  1 forward, 2 right negative, 3 down negative
    assert flu_to_frd((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert frd_to_flu((1.0, -2.0, -3.0)) == (1.0, 2.0, 3.0)
    # thrust along body z: +z FLU is −z FRD
    assert flu_to_frd((0.0, 0.0, 10.0)) == (0.0, 0.0, -10.0)


@given(vec3)
def test_vector_round_trips(v):
    assert ned_to_enu(enu_to_ned(v)) == tuple(v)
    assert enu_to_ned(ned_to_enu(v)) == tuple(v)
    assert frd_to_flu(flu_to_frd(v)) == tuple(v)
    assert flu_to_frd(frd_to_flu(v)) == tuple(v)


def test_quaternion_hand_examples():
    # yaw 0 in ENU (nose east) = yaw +90° in NED
    q = quat_enu_flu_to_ned_frd((1.0, 0.0, 0.0, 0.0))
    close(q, (S, 0.0, 0.0, S))
    close(Quaternion(*q).to_euler_zyx(), (0.0, 0.0, math.pi / 2))
    # nose north: ENU yaw +90° = NED yaw 0 (identity)
    q = quat_enu_flu_to_ned_frd(Quaternion.from_euler_zyx(0, 0, math.pi / 2))
    same_rotation(q, (1.0, 0.0, 0.0, 0.0))
    # nose up 0.3 rad: FLU pitch is −0.3 (about the left axis), FRD pitch is +0.3
    q = quat_enu_flu_to_ned_frd(Quaternion.from_euler_zyx(0.0, -0.3, 0.0))
    close(Quaternion(*q).to_euler_zyx(), (0.0, 0.3, math.pi / 2))
    # right wing down 0.2 rad: positive roll in both FLU (left wing up) and FRD
    q = quat_enu_flu_to_ned_frd(Quaternion.from_euler_zyx(0.2, 0.0, 0.0))
    close(Quaternion(*q).to_euler_zyx(), (0.2, 0.0, math.pi / 2))
    # MAVLink's q for yaw 30° (north-east-ish) comes back as ENU yaw 60°
    q_ned = Quaternion.from_euler_zyx(0.0, 0.0, math.radians(30))
    close(Quaternion(*quat_ned_frd_to_enu_flu(q_ned)).to_euler_zyx(), (0.0, 0.0, math.radians(60)))


@given(unit_q, vec3)
def test_quaternion_conversion_is_consistent_with_vectors(q, v):
    """R_ned_frd · v_frd must equal the NED form of R_enu_flu · v_flu."""
    q_ned = Quaternion(*quat_enu_flu_to_ned_frd(q))
    assert abs(q_ned.norm() - 1.0) < 1e-12
    close(q_ned.rotate(flu_to_frd(v)), enu_to_ned(q.rotate(v)), 1e-9)
    q_enu = Quaternion(*quat_ned_frd_to_enu_flu(q))
    close(q_enu.rotate(frd_to_flu(v)), ned_to_enu(q.rotate(v)), 1e-9)


@given(unit_q)
def test_quaternion_round_trips_exactly(q):
    close(quat_ned_frd_to_enu_flu(quat_enu_flu_to_ned_frd(q)), q, 1e-15)
    close(quat_enu_flu_to_ned_frd(quat_ned_frd_to_enu_flu(q)), q, 1e-15)


@given(st.floats(-math.pi, math.pi))
def test_yaw_conversion(yaw_enu):
    q_ned = Quaternion(*quat_enu_flu_to_ned_frd(Quaternion.from_euler_zyx(0, 0, yaw_enu)))
    yaw_ned = q_ned.to_euler_zyx()[2]
    assert abs(math.remainder(yaw_enu_to_ned(yaw_enu) - yaw_ned, 2 * math.pi)) < 1e-9
    assert abs(math.remainder(yaw_ned_to_enu(yaw_enu_to_ned(yaw_enu)) - yaw_enu, 2 * math.pi)) < 1e-12


def _hamilton(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """a ⊗ b from its definition, term order w, x, y, z as written in the textbook formula."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


special = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, math.inf, -math.inf])
component = st.one_of(st.floats(-2.0, 2.0), special)


@given(st.tuples(component, component, component, component))
def test_quaternion_maps_are_the_two_products_to_the_bit(q):
    """Both maps are q_NE ⊗ q ⊗ q_LF (q_NE a half turn about (1, 1, 0)/√2 with w = 0 and the sign
    that maps identity to w > 0, q_LF the half turn about x): every bit, signed zeros and
    non-finite components included, as the two products computed in full."""
    s = math.sqrt(0.5)
    want = _hamilton(_hamilton((0.0, -s, -s, 0.0), q), (0.0, 1.0, 0.0, 0.0))
    for got in (quat_enu_flu_to_ned_frd(q), quat_ned_frd_to_enu_flu(q)):
        assert np.array(got).tobytes() == np.array(want).tobytes()
