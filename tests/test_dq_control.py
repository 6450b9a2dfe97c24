"""DQ controllers: algebraic identities (errors = the DQ algebra's, force split = taut model,
attitude extraction, analytic feed-forward = numerical derivative), gains/factory contracts, and
closed loops on the independent simulator (sitl_sim) through both output paths:
torque level (Plant.step_wrench) and autopilot (InnerLoopSim.step_attitude)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.algebra.dual_quaternion import DualQuaternion
from companion.algebra.quaternion import Quaternion
from companion.algebra.twist import body_twist, pose_error, twist_error
from companion.control.attitude import (
    attitude_error,
    attitude_torque,
    body_rates_from_force,
    force_to_attitude,
)
from companion.control.dq_load import DQLoadController, unit_vector_derivatives
from companion.control.dq_pose import DQPoseController
from companion.control.factory import make_controller_set, resolve_gains
from companion.control.gains import (
    INNER_LOOP_BANDWIDTH_RAD_S,
    TIME_SCALE_SEPARATION,
    GainsError,
    default_gains,
    design_dq_gains,
    dq_gains_to_mapping,
    loop_frequencies,
    match_geometric_gains,
    paper_gains,
)
from companion.model.cargo import cable_state, swing_angle_rad, taut_accelerations
from companion.model.state import CargoParams, CargoState, Reference

PARAMS = CargoParams()
E3 = np.array([0.0, 0.0, 1.0])


def _rand_quat(rng: np.random.Generator, max_angle: float = math.pi) -> Quaternion:
    axis = rng.normal(size=3)
    return Quaternion.from_axis_angle(tuple(axis / np.linalg.norm(axis)), rng.uniform(0, max_angle))


# --- attitude extraction and law -------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_force_to_attitude_points_thrust_along_force_for_any_yaw(seed: int) -> None:
    rng = np.random.default_rng(seed)
    F = rng.normal(size=3) * 3.0 + np.array([0, 0, 5.0])
    yaw = rng.uniform(-math.pi, math.pi)
    q_d, q_t, _ = force_to_attitude(tuple(F), yaw)
    assert q_d.norm() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(q_d.rotate((0, 0, 1)), F / np.linalg.norm(F), atol=1e-12)
    assert q_t[3] == 0.0  # swing part: horizontal axis, so yaw is exactly the twist about e3
    # twist–swing: q_d = q_z(yaw) ⊗ q_t
    q_z = Quaternion.from_axis_angle((0, 0, 1), yaw)
    np.testing.assert_allclose(tuple(q_z * q_t), tuple(q_d), atol=1e-12)
    # level force: the attitude is the pure yaw
    q_lvl, _, _ = force_to_attitude((0.0, 0.0, 7.0), yaw)
    assert q_lvl.to_euler_zyx()[2] == pytest.approx(math.remainder(yaw, 2 * math.pi), abs=1e-12)


finite = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(fx=finite, fy=finite, fz=st.floats(min_value=-20.0, max_value=20.0), yaw=st.floats(-10.0, 10.0))
def test_force_to_attitude_property(fx: float, fy: float, fz: float, yaw: float) -> None:
    """Unit attitude whose body z is F/|F| for every force (bar ~0) and yaw; twist angle = yaw."""
    F = np.array([fx, fy, fz])
    if np.linalg.norm(F) < 1e-6:
        return
    q_d, q_t, _ = force_to_attitude((fx, fy, fz), yaw)
    assert q_d.norm() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(q_d.rotate((0, 0, 1)), F / np.linalg.norm(F), atol=1e-9)
    assert q_t[3] == 0.0


def test_force_to_attitude_down_and_zero() -> None:
    q_d, _, _ = force_to_attitude((0.0, 0.0, -3.0), 0.3)
    np.testing.assert_allclose(q_d.rotate((0, 0, 1)), (0, 0, -1), atol=1e-12)
    q0, _, _ = force_to_attitude((0.0, 0.0, 0.0), 0.3)
    np.testing.assert_allclose(q0.rotate((0, 0, 1)), (0, 0, 1), atol=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_body_rate_feedforward_is_the_derivative_of_the_extraction(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    F = rng.normal(size=3) * 3.0 + np.array([0, 0, 6.0])
    dF = rng.normal(size=3) * 5.0
    yaw, dyaw = rng.uniform(-3, 3), rng.uniform(-2, 2)
    h = 1e-6
    q0, _, _ = force_to_attitude(tuple(F), yaw)
    q1, _, _ = force_to_attitude(tuple(F + h * dF), yaw + h * dyaw)
    d = q0.conj() * q1
    numeric = 2.0 * np.array(d.vec) / h
    np.testing.assert_allclose(body_rates_from_force(tuple(F), tuple(dF), yaw, dyaw), numeric, atol=1e-4)


def test_attitude_error_is_the_log_of_the_pose_error() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        q, q_d = _rand_quat(rng), _rand_quat(rng)
        th, q_e = attitude_error(tuple(q), tuple(q_d))
        expected = (q_d.conj() * q).canonical()
        np.testing.assert_allclose(tuple(q_e), tuple(expected), atol=1e-12)
        np.testing.assert_allclose(th, expected.to_rotation_vector(), atol=1e-9)
        # the paper's 2 ln q̂_e real part (DQ algebra)
        qe_dq = pose_error(
            DualQuaternion.from_rotation_translation(q, (0, 0, 0)),
            DualQuaternion.from_rotation_translation(q_d, (0, 0, 0)),
        ).canonical()
        np.testing.assert_allclose(th, 2.0 * np.array(qe_dq.log_decoupled().real_vec), atol=1e-9)


def test_attitude_law_zero_at_target_and_restoring() -> None:
    J = PARAMS.inertia_diag_kg_m2
    q = Quaternion.from_axis_angle((1, 0, 0), 0.2)
    w = (0.3, -0.2, 0.1)
    tau, _ = attitude_torque(J, tuple(q), w, tuple(q), w, (100.0,) * 3, (20.0,) * 3)
    # at the target with matching rates only the gyroscopic term (ω × Jω) and −ω×ω_d'=0 remain
    Jw = np.array(J) * np.array(w)
    np.testing.assert_allclose(tau, np.cross(w, Jw), atol=1e-12)
    # a roll error gives a restoring roll torque
    tau2, th2 = attitude_torque(J, tuple(q), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (100.0,) * 3, (20.0,) * 3)
    assert th2[0] == pytest.approx(0.2)
    assert tau2[0] < 0 and abs(tau2[1]) < 1e-12


# --- DQ pose controller: its errors are the DQ algebra's ------------------------------------------


def test_pose_controller_errors_equal_dq_algebra() -> None:
    rng = np.random.default_rng(21)
    ctl = DQPoseController(PARAMS, default_gains("dq"))
    for _ in range(10):
        q = _rand_quat(rng, 0.8)
        p, v = rng.normal(size=3), rng.normal(size=3)
        pd, vd = rng.normal(size=3), rng.normal(size=3)
        q_d = _rand_quat(rng, 0.8)
        st = CargoState(0.0, tuple(p), tuple(v), tuple(q), (0.1, 0.2, 0.3), (0, 0, 0), (0, 0, 0))
        ref = Reference(0.0, tuple(pd), tuple(vd), target="uav")
        te, se = ctl.translational_errors(st, ref)
        qh = DualQuaternion.from_rotation_translation(q, tuple(p))
        qh_d = DualQuaternion.from_rotation_translation(q_d, tuple(pd))
        q_e = pose_error(qh, qh_d)
        np.testing.assert_allclose(te, 2.0 * np.array(q_e.log_decoupled().dual_vec), atol=1e-9)
        xi = body_twist(q, (0.1, 0.2, 0.3), tuple(v))
        xi_d = body_twist(q_d, (0.0, 0.0, 0.0), tuple(vd))  # desired twist with ω_d = 0
        np.testing.assert_allclose(se, twist_error(xi, xi_d, q_e).dual_vec, atol=1e-9)


def test_pose_controller_hover_equilibrium_and_yaw() -> None:
    ctl = DQPoseController(PARAMS, default_gains("dq"))
    yaw = 1.1
    q = Quaternion.from_axis_angle((0, 0, 1), yaw)
    st = CargoState(0.0, (1, 2, 3), (0, 0, 0), tuple(q), (0, 0, 0), (1, 2, 0), (0, 0, 0))
    cmd = ctl.update(st, Reference(0.0, (1, 2, 3), yaw_rad=yaw, target="uav"))
    assert cmd.thrust_n == pytest.approx(PARAMS.m_v_kg * PARAMS.g_m_s2)
    np.testing.assert_allclose(cmd.quat_wxyz, tuple(q), atol=1e-12)
    np.testing.assert_allclose(cmd.torque_flu_nm, (0, 0, 0), atol=1e-12)
    with pytest.raises(ValueError):
        ctl.update(st, Reference(0.0, (1, 2, 3), target="load"))


# --- DQ load controller: force split realises the designed accelerations --------------------------


def test_unit_vector_derivatives_match_finite_differences() -> None:
    def a_of(t: float) -> np.ndarray:
        return np.array([math.sin(t), 0.5 * math.cos(2 * t), 9.81 + t * t])

    t, h = 0.7, 1e-4
    a = a_of(t)
    da = (a_of(t + h) - a_of(t - h)) / (2 * h)
    dda = (a_of(t + h) - 2 * a_of(t) + a_of(t - h)) / h**2
    u, du, ddu = unit_vector_derivatives(tuple(a), tuple(da), tuple(dda))

    def unit(t: float) -> np.ndarray:
        x = a_of(t)
        return x / np.linalg.norm(x)

    np.testing.assert_allclose(u, unit(t), atol=1e-12)
    np.testing.assert_allclose(du, (unit(t + h) - unit(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(ddu, (unit(t + h) - 2 * unit(t) + unit(t - h)) / h**2, atol=1e-5)


@pytest.mark.parametrize("seed", range(10))
def test_load_force_split_realises_designed_accelerations(seed: int) -> None:
    """Feed the controller's F_uI into the (Newton-checked) taut model: the load acceleration is
    (q_c·A) q_c − g e3 and the tangential cable acceleration is the one the cable loop asked for;
    in particular, at q_c = q_c^d the load gets exactly the designed acceleration a_d − k_p e − k_v ė."""
    rng = np.random.default_rng(200 + seed)
    gains = design_dq_gains()
    ctl = DQLoadController(PARAMS, gains)
    l = PARAMS.cable_length_m
    tl = rng.normal(size=3)
    q = rng.normal(size=3) * 0.2 + E3
    q /= np.linalg.norm(q)
    dq = rng.normal(size=3) * 0.5
    dq -= (dq @ q) * q
    vl = rng.normal(size=3) * 0.5
    st = CargoState(0.0, tuple(tl + l * q), tuple(vl + l * dq), (1, 0, 0, 0), (0, 0, 0), tuple(tl), tuple(vl))
    ref = Reference(0.0, tuple(tl + rng.normal(size=3) * 0.1), tuple(rng.normal(size=3) * 0.2),
                    tuple(rng.normal(size=3) * 0.5), target="load")
    cmd = ctl.update(st, ref)
    F = np.array([cmd.debug["force_x_n"], cmd.debug["force_y_n"], cmd.debug["force_z_n"]])
    acc_l, ddq, tension = taut_accelerations(PARAMS, tuple(q), tuple(dq), tuple(F))
    kp, kv = np.array(gains.k_pl.dual), np.array(gains.k_vl.dual)
    A = np.array(ref.acc_enu_m_s2) - kp * (tl - ref.pos_enu_m) - kv * (vl - ref.vel_enu_m_s) + 9.81 * E3
    np.testing.assert_allclose(acc_l, (A @ q) * q - 9.81 * E3, atol=1e-9)
    assert tension > 0
    # the cable error shrinks: the commanded tangential acceleration points from q_c towards q_c^d
    qcd = np.array([cmd.debug["qcd_x"], cmd.debug["qcd_y"], cmd.debug["qcd_z"]])
    np.testing.assert_allclose(np.linalg.norm(qcd), 1.0, atol=1e-12)
    np.testing.assert_allclose(qcd, A / np.linalg.norm(A), atol=1e-12)
    assert np.all(np.isfinite(ddq))
    # with q_c = q_c^d, q̇_c = 0 and no reference motion the load gets exactly A − g e3
    st2 = CargoState(0.0, tuple(tl + l * qcd), tuple(vl), (1, 0, 0, 0), (0, 0, 0), tuple(tl), tuple(vl))
    F2 = np.array([ctl.update(st2, ref).debug[k] for k in ("force_x_n", "force_y_n", "force_z_n")])
    acc2, _, _ = taut_accelerations(PARAMS, tuple(qcd), (0, 0, 0), tuple(F2))
    np.testing.assert_allclose(acc2, A - 9.81 * E3, atol=1e-9)


def test_load_controller_cable_loop_sign() -> None:
    """A cable leaning +x with the load on target: the commanded force turns the cable back towards
    the vertical; flipping the sign of the cable feedback (literal eq:F_uI) turns it further out."""
    ctl = DQLoadController(PARAMS, default_gains("dq"))
    l = PARAMS.cable_length_m
    a = 0.1
    st = CargoState(0.0, (l * math.sin(a), 0, 1 + l * math.cos(a)), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0),
                    (0, 0, 1), (0, 0, 0))
    cmd = ctl.update(st, Reference(0.0, (0, 0, 1)))
    F = tuple(cmd.debug[k] for k in ("force_x_n", "force_y_n", "force_z_n"))
    q = (math.sin(a), 0.0, math.cos(a))
    _, ddq, _ = taut_accelerations(PARAMS, q, (0, 0, 0), F)
    tangent = (math.cos(a), 0.0, -math.sin(a))  # direction of increasing lean
    assert np.dot(ddq, tangent) < 0
    # a literal eq:F_uI (+ m_v l k_plr q_ce) would accelerate the lean instead
    q_ce = np.array(q) * math.cos(a) - np.array([0, 0, 1.0])  # q × (q × q_cd) with q_cd = e3
    F_lit = np.array(F) + 2 * PARAMS.m_v_kg * l * np.array(default_gains("dq").k_pl.real) * q_ce
    _, ddq_lit, _ = taut_accelerations(PARAMS, q, (0, 0, 0), tuple(F_lit))
    assert np.dot(ddq_lit, tangent) > 0
    assert cmd.debug["swing_deg"] == pytest.approx(math.degrees(a))


# --- gains and factory -------------------------------------------------------------------------------


def test_paper_gains_are_table1() -> None:
    g = paper_gains()
    assert g.k_pv.real == (10.0, 10.0, 10.0) and g.k_pv.dual == (1.0, 1.0, 4.0)
    assert g.k_vv.real == (1.0, 1.0, 1.0) and g.k_vv.dual == (1.0, 1.0, 4.0)
    assert g.k_pl.real == (2.0, 2.0, 2.0) and g.k_pl.dual == (1.0, 1.0, 4.0)
    assert g.k_vl.real == (0.5, 0.5, 0.5) and g.k_vl.dual == (1.0, 1.0, 4.0)
    wz = loop_frequencies(g)
    assert wz["attitude"][0][0] == pytest.approx(math.sqrt(10))
    assert wz["attitude"][1][0] == pytest.approx(0.158, abs=1e-3)


def test_default_gains_follow_the_rule_and_time_scale_separation() -> None:
    wz = loop_frequencies(default_gains("dq"))
    pos, cab, att = wz["load_position"][0][0], wz["cable_direction"][0][0], wz["attitude"][0][0]
    sep, bw = TIME_SCALE_SEPARATION, INNER_LOOP_BANDWIDTH_RAD_S
    assert sep >= 3.0
    # each outer loop ≥ 3× slower than the loop inside it, from the autopilot's attitude bandwidth
    assert cab <= bw / sep + 0.05 and pos <= cab / sep + 0.05  # rounding to 0.1 rad/s
    assert att >= sep * cab  # the torque-level attitude law that replaces the inner loop
    assert wz["uav_position"][0][0] <= bw / sep
    for loop in wz.values():
        for zeta in loop[1]:
            assert 0.5 <= zeta <= 1.0


def _attitude_gain(w_rad_s: float, amp_rad: float = math.radians(2.0)) -> float:
    """|roll(jω)/roll_sp(jω)| of the default inner loop in hover with the load hanging (sine setpoint,
    the last 2 periods after ≥ 2 s of settling, one Fourier bin)."""
    from sitl_sim.plant.inner_loop import InnerLoopSim
    from sitl_sim.plant.params import load_vehicle
    from sitl_sim.plant.physics import Plant

    vp = load_vehicle()
    plant = Plant(vp, 0.001)
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 5.3), load_pos_enu_m=(0.0, 0.0, 5.0),
                    rotor_thrust_n=(vp.m_total_kg * vp.g_m_s2 / 4.0,) * 4)
    loop = InnerLoopSim(plant)
    thr = loop.thrust_curve.hover_thrust_norm_with_load(vp.m_l_kg)
    period = 2.0 * math.pi / w_rad_s
    n = round((2.0 + 4.0 * period) / 0.001)
    n_keep = round(2.0 * period / 0.001)
    acc_y, acc_u = 0j, 0j
    for k in range(n):
        t = k * 0.001
        a = amp_rad * math.sin(w_rad_s * t)
        loop.step_attitude((math.cos(a / 2), math.sin(a / 2), 0.0, 0.0), thr, 0.001)
        if k >= n - n_keep:
            q = plant.state.uav_quat_wxyz
            c = complex(math.cos(w_rad_s * (t + 0.001)), -math.sin(w_rad_s * (t + 0.001)))
            acc_y += 2.0 * math.atan2(q[1], q[0]) * c
            acc_u += amp_rad * math.sin(w_rad_s * (t + 0.001)) * c
    return abs(acc_y / acc_u)


def test_rule_bandwidth_is_the_measured_inner_loop_bandwidth() -> None:
    # the rule's bandwidth is at or below the −3 dB point of the tuned inner loop's roll attitude
    # response (PX4's 250 Hz rate loop, gyro filter and D term on the filtered gyro's derivative:
    # gain 0.737 at 14, 0.710 at 15, 0.698 at 15.5, 0.588 at 20 rad/s, −3 dB ≈ 15.1 rad/s; with
    # the D term on the unfiltered gyro 0.709 at 15.5, −3 dB ≈ 15.6; on the earlier 1 ms loop on
    # the true rate 0.713 at 16.5, −3 dB ≈ 16.7; before the retune (rate P 0.2, attitude P 10)
    # 0.72 at 15; PX4 stock gains: 0.50 at 15)
    bw = INNER_LOOP_BANDWIDTH_RAD_S
    assert _attitude_gain(bw) > 1 / math.sqrt(2)
    assert _attitude_gain(1.33 * bw) < 1 / math.sqrt(2)


def test_geometric_matching_gives_equal_linearised_loops() -> None:
    p = PARAMS
    dq = default_gains("dq")
    geo = match_geometric_gains(dq, p)
    assert geo == default_gains("geometric", p)
    # k/inertia of each geometric loop equals the DQ gain (ωn² and 2ζωn per axis)
    np.testing.assert_allclose(np.array(geo.k_x) / p.m_total_kg, dq.k_pl.dual)
    np.testing.assert_allclose(np.array(geo.k_w) / (p.m_v_kg * p.cable_length_m), dq.k_vl.real)
    np.testing.assert_allclose(np.array(geo.k_R) / np.array(p.inertia_diag_kg_m2), dq.k_pv.real)
    np.testing.assert_allclose(np.array(geo.k_v_uav) / p.m_v_kg, dq.k_vv.dual)


def test_factory_round_trip_and_errors() -> None:
    mapping = dq_gains_to_mapping(paper_gains())
    cs = make_controller_set("dq", PARAMS, mapping)
    assert cs.name == "dq" and cs.pose.name == "dq_pose" and cs.load.name == "dq_load"
    assert cs.load.gains == paper_gains()
    assert resolve_gains("dq", PARAMS, None) == default_gains("dq")
    bad = [
        ({**mapping, "k_xx": 1}, "k_xx"),
        ({k: v for k, v in mapping.items() if k != "k_vl"}, "k_vl"),
        ({**mapping, "k_pv": {"real": [1, 2], "dual": 1}}, "k_pv.real"),
        ({**mapping, "k_pv": {"real": [1, 2, -3], "dual": 1}}, "k_pv.real[2]"),
        ({**mapping, "k_pv": {"real": 1, "dual": "x"}}, "k_pv.dual"),
        ({**mapping, "k_pv": {"real": 1, "dual": float("nan")}}, "k_pv.dual"),
        ({**mapping, "k_pv": {"real": 1}}, "k_pv.dual"),
        ({**mapping, "k_pv": 3}, "k_pv"),
    ]
    for gains, field in bad:
        with pytest.raises(GainsError) as exc:
            make_controller_set("dq", PARAMS, gains)
        assert exc.value.field == field, (gains, exc.value)
        assert str(exc.value).startswith(field + ": ")
        assert "\n" not in str(exc.value)
    with pytest.raises(GainsError) as exc:
        make_controller_set("pid", PARAMS, None)
    assert exc.value.field == "type"
    with pytest.raises(GainsError) as exc:
        resolve_gains("geometric", PARAMS, {"k_x": 1})
    assert exc.value.field == "k_v"
    matched = resolve_gains("geometric", PARAMS, {"match_dq": mapping})
    assert matched == match_geometric_gains(paper_gains(), PARAMS)
    with pytest.raises(GainsError) as exc:
        resolve_gains("geometric", PARAMS, {"match_dq": {**mapping, "k_pl": {"real": 0, "dual": 1}}})
    assert exc.value.field == "match_dq.k_pl.real"


# --- closed loops on the independent simulator ----------------------------------------------------

from benchmarks.bench_control import fly_controller  # noqa: E402
from sitl_sim.plant import params as sim_params  # noqa: E402
from sitl_sim.plant import physics  # noqa: E402

VEHICLE = sim_params.load_vehicle(sim_params.DEFAULT_VEHICLE_PATH)
NOMINAL = CargoParams(VEHICLE.m_v_kg, VEHICLE.m_l_kg, VEHICLE.cable_length_m, VEHICLE.inertia_diag_kg_m2,
                      VEHICLE.g_m_s2)
CONTROL_DT = 0.01


_fly = fly_controller  # the loop of benchmarks/bench_control.py (100 Hz, both output paths)


def _swing_deg(s) -> float:  # type: ignore[no-untyped-def]
    q, _, _ = cable_state(s.uav_pos_enu_m, s.uav_vel_enu_m_s, s.load_pos_enu_m, s.load_vel_enu_m_s)
    return math.degrees(swing_angle_rad(q))


HANGING_STARTS = [
    # (initial swing deg about y, about x, load velocity, load offset from target)
    (15.0, 0.0, (0.3, 0.0, 0.0), (0.1, -0.1, 0.0)),
    (-10.0, 8.0, (0.0, -0.2, 0.1), (-0.1, 0.05, 0.05)),
]


@pytest.mark.parametrize("path", ["torque", "autopilot"])
@pytest.mark.parametrize("start", HANGING_STARTS)
def test_dq_load_controller_stabilises_hanging_hover(path: str, start) -> None:  # type: ignore[no-untyped-def]
    """From a swinging, offset start the swing falls below 1° within 4 s and stays there, and the
    load ends within 2 cm of the hover point."""
    sy, sx, vel, off = start
    ctl = make_controller_set("dq", NOMINAL, None).load
    plant = physics.Plant(VEHICLE, dt_s=0.001)
    l = VEHICLE.cable_length_m
    target = (0.0, 0.0, 1.0)
    lp = tuple(target[i] + off[i] for i in range(3))
    ay, ax = math.radians(sy), math.radians(sx)
    d = np.array([math.sin(ay) * math.cos(ax), -math.sin(ax), math.cos(ay) * math.cos(ax)])
    plant.set_state(uav_pos_enu_m=tuple(np.array(lp) + l * d), load_pos_enu_m=lp, load_vel_enu_m_s=vel,
                    uav_vel_enu_m_s=vel)
    log = _fly(ctl, plant, lambda t: Reference(t, target), 8.0, path)
    late = [(t, s) for t, s, _ in log if t >= 4.0]
    assert max(_swing_deg(s) for _, s in late) < 1.0
    assert all(s.cable_taut for _, s in late)
    final = np.array(log[-1][1].load_pos_enu_m)
    assert np.linalg.norm(final - target) < 0.02


def _circle(radius: float, period_s: float, center, target: str):  # type: ignore[no-untyped-def]
    w = 2 * math.pi / period_s
    cx, cy, cz = center

    def ref(t: float) -> Reference:
        c, s = math.cos(w * t), math.sin(w * t)
        r = radius
        return Reference(
            t,
            (cx + r * c, cy + r * s, cz),
            (-r * w * s, r * w * c, 0.0),
            (-r * w * w * c, -r * w * w * s, 0.0),
            (r * w**3 * s, -r * w**3 * c, 0.0),
            (r * w**4 * c, r * w**4 * s, 0.0),
            target=target,
        )

    return ref


@pytest.mark.parametrize("path", ["torque", "autopilot"])
def test_dq_load_controller_tracks_a_circle(path: str) -> None:
    """Circle of radius 1 m, period 8 s (0.79 m/s, 0.62 m/s²), started on the circle at rest:
    after the first 4 s the load stays within 3 cm of the reference."""
    ctl = make_controller_set("dq", NOMINAL, None).load
    plant = physics.Plant(VEHICLE, dt_s=0.001)
    ref = _circle(1.0, 8.0, (-1.0, 0.0, 1.0), "load")
    lp = ref(0.0).pos_enu_m
    plant.set_state(uav_pos_enu_m=(lp[0], lp[1], lp[2] + VEHICLE.cable_length_m), load_pos_enu_m=lp)
    log = _fly(ctl, plant, ref, 12.0, path)
    errs = [np.linalg.norm(np.subtract(s.load_pos_enu_m, ref(t).pos_enu_m)) for t, s, _ in log if t >= 4.0]
    assert max(errs) < 0.03


@pytest.mark.parametrize("path", ["torque", "autopilot"])
def test_dq_pose_controller_slack_hover_from_perturbed_start(path: str) -> None:
    """UAV alone (load resting on the ground, cable slack throughout): from 0.19 m off, tilted 20°,
    moving and rotating, it settles within 2 cm of the target within 4 s with the desired yaw
    (on the autopilot path the first swerve briefly straightens the cable; the load stays down)."""
    ctl = make_controller_set("dq", NOMINAL, None).pose
    plant = physics.Plant(VEHICLE, dt_s=0.001)
    target = (0.0, 0.0, 0.2)
    plant.set_state(
        uav_pos_enu_m=(0.1, -0.15, 0.1), load_pos_enu_m=(0.0, 0.0, 0.0),
        uav_quat_wxyz=tuple(Quaternion.from_axis_angle((1, 1, 0), math.radians(20))),
        uav_vel_enu_m_s=(0.3, 0.0, 0.0), uav_omega_flu_rad_s=(0.5, -0.5, 0.3),
    )
    log = _fly(ctl, plant, lambda t: Reference(t, target, yaw_rad=0.5, target="uav"), 6.0, path)
    late = [s for t, s, _ in log if t >= 4.0]
    assert all(np.linalg.norm(np.subtract(s.uav_pos_enu_m, target)) < 0.02 for s in late)
    assert all(s.load_on_ground and not s.cable_taut for s in late)
    yaw = Quaternion(*late[-1].uav_quat_wxyz).to_euler_zyx()[2]
    assert yaw == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("path", ["torque", "autopilot"])
def test_dq_pose_controller_tracks_a_circle(path: str) -> None:
    ctl = make_controller_set("dq", NOMINAL, None).pose
    plant = physics.Plant(VEHICLE, dt_s=0.001)
    ref = _circle(1.0, 8.0, (-1.0, 0.0, 2.0), "uav")
    p0 = ref(0.0).pos_enu_m
    plant.set_state(uav_pos_enu_m=p0, load_pos_enu_m=(p0[0], p0[1], p0[2] - 0.2))
    plant.cut_cable()  # the UAV alone (the load drops away)
    log = _fly(ctl, plant, ref, 12.0, path)
    errs = [np.linalg.norm(np.subtract(s.uav_pos_enu_m, ref(t).pos_enu_m)) for t, s, _ in log if t >= 4.0]
    assert max(errs) < 0.05


def test_paper_sim1_track_error_with_the_default_gains() -> None:
    """Sim 1 (config/missions/paper_sim1.yaml, inner-loop path, the Table I Track reference with its
    acceleration steps): Track load error max / rms measured dq 0.0539 / 0.0191 m, geometric (with
    the commanded-force feed-forward) 0.0539 / 0.0190 m: the two laws are the same on the taut cable
    up to the centripetal term in the geometric desired direction (docs/results.md). No ranking
    is asserted: each must meet the bound on its own. The bound was 0.05 m (measured 0.044 then)
    until the inner loop got PX4's 250 Hz rate loop and gyro filters (issue 9): that lowered its
    bandwidth to 15.6 rad/s, the gain rule to 15.5 rad/s (cable 5.2, position 1.7 rad/s) and the
    figure to 0.0516 m (0.0470 with the new inner loop and the old rule). PX4's D term (on the
    filtered gyro's derivative, measured against the real PX4) lowered them again: −3 dB at
    15.1 rad/s, rule 15.0 (cable 5.0, position 1.7), 0.0539 m (0.0517 with the 15.5 rule)."""
    from pathlib import Path

    from companion.mission.load import load_mission
    from companion.offline.simulate import simulate

    mission = load_mission(Path(__file__).resolve().parents[1] / "config" / "missions" / "paper_sim1.yaml")
    track = {}
    for kind in ("dq", "geometric"):
        s = simulate(mission, controller=kind, attitude_path="inner_loop", plots=False,
                     stop_after_mode="Track").summary
        assert s["completed"]
        assert [p["mode"] for p in s["phases"]][:4] == ["Setup", "Pull", "Raise", "Track"]
        track[kind] = s["track"]
    for kind in ("dq", "geometric"):
        assert track[kind]["load_pos_err_max_m"] < 0.055 and track[kind]["load_pos_err_rms_m"] < 0.021


def test_paper_sim1_smoothed_meets_the_one_centimetre_goal() -> None:
    """config/missions/paper_sim1_smoothed.yaml (NOT the Table I trajectory: its Track reference
    blended over 0.5 s): Track load error max measured dq 0.0046 m, geometric 0.0042 m (inner-loop
    path; docs/sim1_tuning.md §4): both under the 0.01 m goal, which the literal reference cannot
    reach through this inner loop (test above)."""
    from pathlib import Path

    from companion.mission.load import load_mission
    from companion.offline.simulate import simulate

    root = Path(__file__).resolve().parents[1] / "config" / "missions"
    mission = load_mission(root / "paper_sim1_smoothed.yaml")
    for kind in ("dq", "geometric"):
        s = simulate(mission, controller=kind, attitude_path="inner_loop", plots=False,
                     stop_after_mode="Track").summary
        assert s["completed"]
        assert [p["mode"] for p in s["phases"]][:4] == ["Setup", "Pull", "Raise", "Track"]
        assert s["track"]["load_pos_err_max_m"] < 0.0055 and s["track"]["load_pos_err_rms_m"] < 0.0017
