"""The MAVLink boundary: ENU/FLU ⇄ NED/FRD round trips and hand-checked cases, newtons ⇄ normalised."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.algebra.quaternion import Quaternion
from companion.link import boundary as b
from companion.model.state import Command

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
unit_quat = (
    st.tuples(*(st.floats(-1, 1, allow_nan=False),) * 4)
    .filter(lambda q: sum(c * c for c in q) > 1e-3)
    .map(lambda q: Quaternion(*q).normalized().as_tuple())
)


def close(a, b_, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b_, strict=True))


def same_rotation(q1, q2, tol=1e-9):
    d = abs(sum(x * y for x, y in zip(q1, q2, strict=True)))
    return abs(d - 1.0) < tol


@given(vec3)
def test_position_velocity_rate_round_trips(v):
    assert close(b.pos_ned_to_enu(b.pos_enu_to_ned(v)), v)
    assert close(b.vel_ned_to_enu(b.vel_enu_to_ned(v)), v)
    assert close(b.rates_frd_to_flu(b.rates_flu_to_frd(v)), v)


@given(unit_quat)
def test_quaternion_round_trip(q):
    back = b.quat_ned_frd_to_enu_flu(b.quat_enu_flu_to_ned_frd(q))
    assert same_rotation(back, q)


@given(unit_quat, vec3)
@settings(max_examples=50)
def test_quaternion_conversion_rotates_vectors_consistently(q_enu_flu, v_flu):
    # rotating a body vector in ENU/FLU, then converting to NED, equals converting the vector
    # to FRD and rotating it with the converted quaternion
    q_ned_frd = b.quat_enu_flu_to_ned_frd(q_enu_flu)
    lhs = b.pos_enu_to_ned(Quaternion(*q_enu_flu).rotate(v_flu))
    rhs = Quaternion(*q_ned_frd).rotate(b.rates_flu_to_frd(v_flu))
    assert close(lhs, rhs, 1e-6 * (1 + max(abs(c) for c in v_flu)))


def test_hand_checked_examples():
    # 1 m east, 2 m north, 3 m up  ->  NED (2, 1, -3)
    assert b.pos_enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    # body rate about FLU z (yawing left, counter-clockwise seen from above) is -z in FRD
    assert b.rates_flu_to_frd((0.1, 0.2, 0.3)) == (0.1, -0.2, -0.3)
    # level, facing east in ENU (identity) = yaw +90 deg in NED
    q = b.quat_enu_flu_to_ned_frd((1.0, 0.0, 0.0, 0.0))
    assert same_rotation(q, (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))
    # facing north in ENU (yaw +90 deg about up) = yaw 0 in NED = MAVLink identity
    qn = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    assert same_rotation(b.quat_enu_flu_to_ned_frd(qn), (1.0, 0.0, 0.0, 0.0))
    # pitched nose-up by 10 deg in FLU (rotation about +y left is nose *down*): check via thrust
    # axis: body z (FLU) in ENU tilts; in NED the body z (FRD, down) must be its negation
    q_tilt = Quaternion.from_axis_angle((1.0, 0.0, 0.0), math.radians(10)).as_tuple()
    z_enu = Quaternion(*q_tilt).rotate((0.0, 0.0, 1.0))
    z_ned = Quaternion(*b.quat_enu_flu_to_ned_frd(q_tilt)).rotate((0.0, 0.0, 1.0))
    assert close(b.pos_enu_to_ned(z_enu), tuple(-c for c in z_ned), 1e-12)


def test_normalize_quat_rejects_garbage():
    with pytest.raises(ValueError):
        b.normalize_quat((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        b.normalize_quat((float("nan"), 0.0, 0.0, 1.0))
    assert b.normalize_quat((-2.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)


def test_thrust_linear_curve_anchored_at_hover():
    m = b.ThrustMapper(vehicle_mass_kg=0.7, thr_hover=0.37, g_m_s2=9.81)
    hover = m.newton_to_norm(0.7 * 9.81)
    assert hover.thrust_norm == pytest.approx(0.37)
    assert not hover.saturated
    half = m.newton_to_norm(0.35 * 9.81)
    assert half.thrust_norm == pytest.approx(0.185)
    assert m.norm_to_newton(0.37) == pytest.approx(0.7 * 9.81)
    assert m.max_thrust_n == pytest.approx(0.7 * 9.81 / 0.37)
    assert m.hover_norm_with_load(0.05) == pytest.approx(0.37 * 0.75 / 0.7)
    # re-anchored from a PARAM read
    assert m.with_hover(0.5).newton_to_norm(0.7 * 9.81).thrust_norm == pytest.approx(0.5)


@given(st.floats(min_value=0.0, max_value=18.0))
def test_thrust_round_trip_inside_range(thrust_n):
    m = b.ThrustMapper(0.7, 0.37)
    sp = m.newton_to_norm(thrust_n)
    assert not sp.saturated
    assert m.norm_to_newton(sp.thrust_norm) == pytest.approx(thrust_n, rel=1e-12, abs=1e-12)


def test_thrust_saturation_is_reported_and_counted():
    m = b.ThrustMapper(0.7, 0.37)
    hi = m.newton_to_norm(100.0)
    assert hi.saturated and hi.thrust_norm == 1.0 and hi.thrust_norm_raw > 1.0
    lo = m.newton_to_norm(-5.0)
    assert lo.saturated and lo.thrust_norm == 0.0 and lo.thrust_norm_raw < 0.0
    nan = m.newton_to_norm(float("nan"))
    assert nan.saturated and nan.thrust_norm == 0.0
    assert m.saturation_count == 3


@pytest.mark.parametrize(
    "bad",
    [
        dict(vehicle_mass_kg=0.0, thr_hover=0.5),
        dict(vehicle_mass_kg=1.0, thr_hover=1.0),
        dict(vehicle_mass_kg=1.0, thr_hover=0.0),
    ],
)
def test_thrust_mapper_rejects_bad_config(bad):
    with pytest.raises(ValueError):
        b.ThrustMapper(**bad)


def test_attitude_target_from_command_round_trip():
    m = b.ThrustMapper(0.7, 0.37)
    q = Quaternion.from_euler_zyx(0.1, -0.2, 0.7).as_tuple()
    cmd = Command(quat_wxyz=q, thrust_n=8.0, body_rate_ff_flu_rad_s=(0.1, 0.2, 0.3))
    sp = b.attitude_target_from_command(cmd, m)
    assert sp.type_mask == b.TYPEMASK_ATTITUDE_AND_THRUST == 7
    assert sp.body_rate_frd_rad_s == (0.0, 0.0, 0.0)
    assert sp.quat_ned_frd_wxyz[0] >= 0.0
    back = b.command_from_attitude_target(sp.quat_ned_frd_wxyz, sp.thrust_norm, m)
    assert same_rotation(back.quat_wxyz, q)
    assert back.thrust_n == pytest.approx(8.0)
    with_rates = b.attitude_target_from_command(cmd, m, send_body_rates=True)
    assert with_rates.type_mask == 0
    assert with_rates.body_rate_frd_rad_s == pytest.approx((0.1, -0.2, -0.3))


@given(
    st.tuples(*(st.floats(-0.3, 0.3),) * 3),
    st.tuples(*(st.floats(-0.05, 0.05),) * 3),
    st.tuples(*(st.floats(-0.5, 0.5),) * 3),
)
@settings(max_examples=60, deadline=None)
def test_attitude_lead_reproduces_the_rate_feed_forward_through_px4s_p_law(att, err, ff):
    """PX4's attitude law (sitl_sim's model of it) fed the lead setpoint commands K e + ω_ff."""
    from sitl_sim.plant.inner_loop import InnerLoopGains, attitude_rate_setpoint

    g = InnerLoopGains()
    gains = (g.MC_ROLL_P, g.MC_PITCH_P, g.MC_YAW_P)
    q = Quaternion.from_euler_zyx(*att).as_tuple()
    qd = (Quaternion(*q) * Quaternion.from_rotation_vector(err)).as_tuple()  # small error
    plain = attitude_rate_setpoint(q, qd, g)
    lead = attitude_rate_setpoint(q, b.attitude_lead(qd, ff, gains), g)
    got = tuple(lead[i] - plain[i] for i in range(3))
    # first order: exact for roll/pitch; yaw goes through PX4's yaw weighting (same gain overall)
    tol = 0.02 + 0.15 * max(abs(c) for c in ff)
    assert close(got, ff, tol), (got, ff)


def test_attitude_lead_is_identity_without_feed_forward():
    q = Quaternion.from_euler_zyx(0.1, 0.2, 0.3).as_tuple()
    assert b.attitude_lead(q, (0.0, 0.0, 0.0), (6.5, 6.5, 2.8)) == q
    lead = b.attitude_lead(q, (0.65, 0.0, 0.0), (6.5, 6.5, 2.8))  # 0.1 rad ahead about body x
    rel = (Quaternion(*q).conj() * Quaternion(*lead)).as_tuple()
    assert 2 * math.atan2(math.hypot(*rel[1:]), rel[0]) == pytest.approx(0.1)
    assert rel[1] > 0 and abs(rel[2]) < 1e-12 and abs(rel[3]) < 1e-12


small_theta = st.tuples(*(st.floats(-0.2, 0.2, allow_nan=False),) * 3)


@settings(max_examples=300, deadline=None)
@given(unit_quat, small_theta)
def test_rotated_ahead_is_the_quaternion_product_bit_for_bit(q, theta):
    """The per-step plain-float q ⊗ exp(θ/2) gives the very floats of companion.algebra's
    Quaternion product and exponential (then normalised), including θ within the sinc's series."""
    expected = b.normalize_quat((Quaternion(*q) * Quaternion.from_rotation_vector(theta)).as_tuple())
    assert b.rotated_ahead(q, theta) == expected
    tiny = tuple(1e-5 * c for c in theta)  # |θ/2| < 1e-4: the series branch of sinc
    assert b.rotated_ahead(q, tiny) == b.normalize_quat(
        (Quaternion(*q) * Quaternion.from_rotation_vector(tiny)).as_tuple())


@settings(max_examples=300, deadline=None)
@given(unit_quat, unit_quat)
def test_body_rotation_vector_takes_one_to_the_other(q1, q2):
    """Independent check from the definition: q1 ⊗ exp(θ/2) is q2 (either sign), |θ| ≤ π."""
    theta = b.body_rotation_vector(q1, q2)
    assert math.hypot(*theta) <= math.pi + 1e-9
    assert same_rotation((Quaternion(*q1) * Quaternion.from_rotation_vector(theta)).as_tuple(), q2, 1e-9)


@settings(max_examples=200, deadline=None)
@given(unit_quat, st.floats(-50.0, 50.0, allow_nan=False), vec3)
def test_attitude_target_is_attitude_target_from_command(q, thrust_n, rates):
    m = b.ThrustMapper(0.7, 0.45, 9.81)
    for send in (False, True):
        cmd = Command(quat_wxyz=q, thrust_n=thrust_n, body_rate_ff_flu_rad_s=rates)
        a = b.attitude_target_from_command(cmd, m, send_body_rates=send)
        assert a == b.attitude_target(q, thrust_n, rates, m, send)
        sp = m.newton_to_norm(thrust_n)
        assert (a.thrust_norm, a.thrust_norm_raw, a.saturated) == (sp.thrust_norm, sp.thrust_norm_raw,
                                                                   sp.saturated)
        assert a.type_mask == (0 if send else b.TYPEMASK_ATTITUDE_AND_THRUST)
        assert a.body_rate_frd_rad_s == (b.rates_flu_to_frd(rates) if send else (0.0, 0.0, 0.0))


# |θ| of the lead: half-angles up to a few rad, down to where cos and the sinc are 1 exactly, and
# far below (the squares would underflow unscaled)
lead_component = st.one_of(st.floats(-4.0, 4.0, allow_nan=False), st.floats(-1e-6, 1e-6, allow_nan=False),
                         st.floats(-1e-300, 1e-300, allow_nan=False))


@settings(max_examples=500, deadline=None)
@given(lead_component, lead_component, lead_component)
def test_the_compiled_norm_rounds_as_math_hypot(x, y, z):
    """numba has no 3-argument hypot; the boundary's own (double-double squares, one Newton
    step) must give CPython's math.hypot to the last bit, or the lead's setpoints would not be
    the Python law's."""
    assert b._hypot3_k(x, y, z) == math.hypot(x, y, z)


def test_the_compiled_norm_rounds_as_math_hypot_on_many_vectors():
    import numpy as np

    rng = np.random.default_rng(7)
    v = rng.standard_normal((20_000, 3)) * np.exp(rng.uniform(-12.0, 1.5, (20_000, 1)))
    bad = [tuple(r) for r in v.tolist() if b._hypot3_k(*r) != math.hypot(*r)]
    assert not bad, bad[:3]


def test_setpoint_is_the_lead_then_attitude_target_bit_for_bit():
    """The fused per-step call gives the very fields of its two parts, and counts the same
    saturations: a turning setpoint, a gap longer than max_gap_s, a repeated time, thrusts that
    clamp at both ends and one that is not finite."""
    gains = (6.5, 6.5, 2.8)
    fused, parts = b.SetpointRateLead(gains), b.SetpointRateLead(gains)
    m_fused, m_parts = b.ThrustMapper(0.7, 0.45, 9.81), b.ThrustMapper(0.7, 0.45, 9.81)
    q0 = Quaternion.from_euler_zyx(0.3, -0.2, 0.1)
    times = [0.01 * i for i in range(60)] + [0.9, 0.9, 0.91] + [0.91 + 0.01 * i for i in range(1, 30)]
    for i, t in enumerate(times):
        q = (q0 * Quaternion.from_rotation_vector((0.4 * t, -0.3 * t * t, 0.2 * math.sin(3 * t)))).as_tuple()
        q = tuple(2.0 * c for c in q) if i % 3 else q  # not normalised: the lead normalises
        thrust = (7.0, -1.0, 40.0, math.inf, 7.5)[i % 5]
        got = fused.setpoint(q, t, thrust, m_fused)
        want = b.attitude_target(parts.lead(q, t), thrust, (0.0, 0.0, 0.0), m_parts)
        assert repr(got) == repr(want) and type(got) is type(want)  # repr: every bit, nan too
        assert fused.rate_flu_rad_s == parts.rate_flu_rad_s
    assert m_fused.saturation_count == m_parts.saturation_count > 0
    with pytest.raises(ValueError):
        fused.setpoint((0.0, 0.0, 0.0, 0.0), 2.0, 7.0, m_fused)
