"""The plant against physical facts: free fall, ground contact, hover, the two-body pendulum,
energy = thrust work, the inelastic cable jerk, constraint drift, motor lag, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from sitl_sim.plant.disturbance import (
    ConstantDisturbance,
    GustDisturbance,
    SumDisturbance,
    WhiteNoiseDisturbance,
)
from sitl_sim.plant.params import VehicleParams, load_vehicle
from sitl_sim.plant.physics import Plant, PlantState

P = load_vehicle()
M_V, M_L, L, G = P.m_v_kg, P.m_l_kg, P.cable_length_m, P.g_m_s2
M = M_V + M_L
MU = M_V * M_L / M


def _energy(s: PlantState, p: VehicleParams = P) -> float:
    v2 = sum(c * c for c in s.uav_vel_enu_m_s)
    vl2 = sum(c * c for c in s.load_vel_enu_m_s)
    w = s.uav_omega_flu_rad_s
    rot = 0.5 * sum(j * c * c for j, c in zip(p.inertia_diag_kg_m2, w))
    return (0.5 * p.m_v_kg * v2 + 0.5 * p.m_l_kg * vl2 + rot
            + p.g_m_s2 * (p.m_v_kg * s.uav_pos_enu_m[2] + p.m_l_kg * s.load_pos_enu_m[2]))


def _momentum(s: PlantState) -> np.ndarray:
    return M_V * np.array(s.uav_vel_enu_m_s) + M_L * np.array(s.load_vel_enu_m_s)


def test_free_fall_of_both_bodies_is_exact() -> None:
    plant = Plant(P)
    p0, pl0 = np.array([1.0, -2.0, 20.0]), np.array([1.1, -2.0, 19.8])
    v0 = np.array([0.5, 1.0, 2.0])
    plant.set_state(uav_pos_enu_m=p0, load_pos_enu_m=pl0, uav_vel_enu_m_s=v0, load_vel_enu_m_s=v0)
    assert not plant.state.cable_taut
    plant.step_rotors((0.0, 0.0, 0.0, 0.0), 1500)
    s = plant.state
    t = 1.5
    drop = np.array([0.0, 0.0, -0.5 * G * t * t])
    assert s.t_s == pytest.approx(t, abs=1e-12)
    assert_allclose(s.uav_pos_enu_m, p0 + v0 * t + drop, atol=1e-10)
    assert_allclose(s.load_pos_enu_m, pl0 + v0 * t + drop, atol=1e-10)
    assert_allclose(s.uav_vel_enu_m_s, v0 + np.array([0, 0, -G * t]), atol=1e-10)
    assert_allclose(s.uav_acc_enu_m_s2, (0.0, 0.0, -G), atol=1e-12)
    assert_allclose(s.load_acc_enu_m_s2, (0.0, 0.0, -G), atol=1e-12)
    assert s.cable_tension_n == 0.0


def test_load_stays_on_the_ground_until_the_pull_exceeds_its_weight() -> None:
    """UAV right above the load, cable just straight, thrust ramped slowly from m_v g upward:
    the load stays (normal force m_l g − t ≥ 0) and leaves exactly when the tension passes m_l g."""
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, L), load_pos_enu_m=(0.0, 0.0, 0.0))
    ramp_n_per_s = 0.5
    left_at = None
    for k in range(2000):
        f = M_V * G + ramp_n_per_s * k * 1e-3
        plant.step_wrench(f, (0.0, 0.0, 0.0))
        s = plant.state
        if s.load_on_ground:
            assert s.load_pos_enu_m == (0.0, 0.0, 0.0)
            assert s.uav_pos_enu_m[2] == pytest.approx(L, abs=1e-12)  # held by the cable
            assert s.cable_tension_n == pytest.approx(f - M_V * G, abs=1e-9)
            assert s.load_normal_force_n == pytest.approx(M_L * G - s.cable_tension_n, abs=1e-9)
            assert s.load_normal_force_n >= 0.0
        elif left_at is None:
            left_at = s.t_s
            assert s.cable_taut
    assert left_at is not None
    # the load leaves in the first step whose thrust pulls more than m_l g (thrust is held per step)
    k_first = next(k for k in range(2000) if ramp_n_per_s * k * 1e-3 > M_L * G)
    assert left_at == pytest.approx((k_first + 1) * 1e-3, abs=1e-12)
    assert plant.state.load_pos_enu_m[2] > 1e-4
    assert plant.state.load_vel_enu_m_s[2] > 0.0


def test_load_on_ground_obeys_coulomb_friction() -> None:
    """Cable taut at 60° from the vertical: the horizontal pull t sin θ is held while it is at most
    mu·(m_l g − t cos θ), and the load slides once it exceeds it."""
    th = math.radians(60.0)
    mu = P.ground_friction_coeff
    # pull at which friction is exceeded: t sin θ = mu (m_l g − t cos θ)
    t_slip = mu * M_L * G / (math.sin(th) + mu * math.cos(th))
    for t_target, slides in ((0.95 * t_slip, False), (1.05 * t_slip, True)):
        plant = Plant(P)
        plant.set_state(uav_pos_enu_m=(L * math.sin(th), 0.0, L * math.cos(th)),
                        load_pos_enu_m=(0.0, 0.0, 0.0))
        # the thrust cancels the UAV's weight; an external force t_target·n on the UAV pulls along the
        # cable, so with the UAV at rest the tension is exactly t_target
        n = np.array([math.sin(th), 0.0, math.cos(th)])
        plant.set_disturbance(ConstantDisturbance(force_enu_n=tuple(t_target * n)))
        plant.step_wrench(M_V * G, (0.0, 0.0, 0.0), 200)
        s = plant.state
        assert s.load_on_ground
        if slides:
            assert s.load_pos_enu_m[0] > 1e-4
            assert s.load_vel_enu_m_s[0] > 0.0
        else:
            assert s.load_pos_enu_m == (0.0, 0.0, 0.0)
            assert s.cable_tension_n == pytest.approx(t_target, rel=1e-9)


def test_sliding_load_stops_by_friction() -> None:
    plant = Plant(P)
    v0 = 1.0
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 0.25), load_pos_enu_m=(0.0, 0.0, 0.0),
                    load_vel_enu_m_s=(v0, 0, 0))
    plant.step_wrench(M_V * G, (0.0, 0.0, 0.0), 300)  # UAV hovers above; the cable stays slack
    s = plant.state
    t_stop = v0 / (P.ground_friction_coeff * G)
    x_stop = v0 * v0 / (2.0 * P.ground_friction_coeff * G)
    assert s.load_vel_enu_m_s == (0.0, 0.0, 0.0)
    assert s.load_pos_enu_m[0] == pytest.approx(x_stop, abs=1e-9)
    assert any(kind == "load_stop" and t == pytest.approx(t_stop, abs=1e-9) for t, kind in plant.event_log)


def test_uav_stands_on_the_ground_and_takes_off_above_its_weight() -> None:
    plant = Plant(P)
    start = dict(uav_pos_enu_m=(L / 2, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))
    plant.set_state(**start)
    s = plant.state
    assert s.uav_on_ground and s.load_on_ground and not s.cable_taut
    plant.step_rotors((0.0, 0.0, 0.0, 0.0), 2000)
    assert plant.state.uav_pos_enu_m == (L / 2, 0.0, 0.0)
    assert plant.state.uav_vel_enu_m_s == (0.0, 0.0, 0.0)
    plant.set_state(**start)
    plant.step_wrench(0.99 * M_V * G, (0.0, 0.0, 0.0), 1000)
    assert plant.state.uav_on_ground and plant.state.uav_pos_enu_m[2] == 0.0
    plant.step_wrench(1.01 * M_V * G, (0.0, 0.0, 0.0), 1000)
    s = plant.state
    assert not s.uav_on_ground
    # climbs at a = 0.01 g from the step it took off (t = 1 s); error one step
    assert s.uav_pos_enu_m[2] == pytest.approx(0.5 * 0.01 * G * 1.0**2, rel=3e-3)


def test_uav_touches_down_and_stops() -> None:
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(3.0, 0.0, 0.5), load_pos_enu_m=(3.0, 0.0, 0.3), uav_vel_enu_m_s=(0, 0, -1),
                    load_vel_enu_m_s=(0, 0, -1))
    plant.step_rotors((0.0,) * 4, 1000)
    s = plant.state
    assert s.uav_on_ground and s.load_on_ground
    assert s.uav_pos_enu_m[2] == 0.0 and s.load_pos_enu_m[2] == 0.0
    assert s.uav_vel_enu_m_s == (0.0, 0.0, 0.0) and s.load_vel_enu_m_s[2] == 0.0
    # the load lands first, at the free-fall time from 0.3 m with vz = -1
    t_land = (-1.0 + math.sqrt(1.0 + 2 * G * 0.3)) / G
    t_ev = [t for t, k in plant.event_log if k == "load_touchdown"]
    assert t_ev and t_ev[0] == pytest.approx(t_land, abs=1e-9)


def test_hover_with_hanging_load_at_the_predicted_rotor_thrust() -> None:
    plant = Plant(P)
    per_rotor = M * G / 4.0
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 1.0 + L), load_pos_enu_m=(0.0, 0.0, 1.0),
                    rotor_thrust_n=(per_rotor,) * 4)
    u = per_rotor / P.max_thrust_per_rotor_n
    plant.step_rotors((u, u, u, u), 5000)
    s = plant.state
    assert s.cable_taut
    assert s.cable_tension_n == pytest.approx(M_L * G, rel=1e-12)
    assert_allclose(s.uav_pos_enu_m, (0.0, 0.0, 1.0 + L), atol=1e-10)
    assert_allclose(s.load_pos_enu_m, (0.0, 0.0, 1.0), atol=1e-10)
    assert_allclose(s.uav_quat_wxyz, (1.0, 0.0, 0.0, 0.0), atol=1e-12)
    # 1 % more thrust: the pair climbs at 0.01 M g / M
    plant.step_rotors((1.01 * u,) * 4, 1000)
    assert plant.state.uav_vel_enu_m_s[2] > 0.0


def test_motor_lag_is_first_order() -> None:
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 0.0), load_pos_enu_m=(0.1, 0.0, 0.0))
    tau = P.motor_time_constant_s
    n = round(tau / plant.dt_s)
    plant.step_rotors((0.2, 0.2, 0.2, 0.2), n)
    target = 0.2 * P.max_thrust_per_rotor_n
    exact = target * (1.0 - math.exp(-n * plant.dt_s / tau))
    # RK4 on y' = (c − y)/τ multiplies the error by R(z) = 1 + z + z²/2 + z³/6 + z⁴/24, z = −h/τ, per step
    z = -plant.dt_s / tau
    rk4 = target * (1.0 - (1 + z + z * z / 2 + z**3 / 6 + z**4 / 24) ** n)
    assert_allclose(plant.state.rotor_thrust_n, (rk4,) * 4, rtol=1e-12)
    assert abs(rk4 - exact) < target * n * abs(z) ** 5 / 120  # the RK4 truncation bound
    assert exact == pytest.approx(target * (1 - math.exp(-1)), rel=1e-12)  # 63 % after one τ
    plant.set_motor_efficiency(2, 0.5)
    plant.step_rotors((2.0, 2.0, 2.0, 2.0), 1000)  # clamped to 1
    tmax = P.max_thrust_per_rotor_n
    assert_allclose(plant.state.rotor_thrust_n, (tmax, tmax, 0.5 * tmax, tmax), rtol=1e-9)


def test_rotor_torques_follow_the_px4_quad_x_layout() -> None:
    """Extra thrust on one rotor at a time (PX4 order: front-right CCW, rear-left CCW, front-left CW,
    rear-right CW) gives the body angular acceleration r × T e3 / J and the drag torque −/+ (k_m/k_f) T."""
    per = 0.3 * P.max_thrust_per_rotor_n
    expected_signs = {0: (-1, -1, -1), 1: (1, 1, -1), 2: (1, -1, 1), 3: (-1, 1, 1)}
    for i, signs in expected_signs.items():
        plant = Plant(P)
        thr = [per] * 4
        thr[i] = 2 * per
        plant.set_state(uav_pos_enu_m=(0, 0, 5), load_pos_enu_m=(0, 0, 4.8), rotor_thrust_n=thr)
        plant.step_rotors([t / P.max_thrust_per_rotor_n for t in thr], 1)
        w = plant.state.uav_omega_flu_rad_s
        assert tuple(int(np.sign(c)) for c in w) == signs, i
        s = P.arm_length_m / math.sqrt(2)
        c = P.torque_to_thrust_m
        dt = plant.dt_s
        jx, jy, jz = P.inertia_diag_kg_m2
        expected = (signs[0] * s * per * dt / jx, signs[1] * s * per * dt / jy, signs[2] * c * per * dt / jz)
        # one step: ω = τ h / J up to the gyroscopic term ω × Jω, which enters at O(h²) (~1e-5 relative)
        assert_allclose(w, expected, rtol=1e-4)


def _pendulum_plant(theta0: float) -> Plant:
    """Taut pair swinging in the x-z plane with the centre of mass at rest at (0, 0, 5)."""
    plant = Plant(P)
    n = np.array([math.sin(theta0), 0.0, math.cos(theta0)])
    com = np.array([0.0, 0.0, 5.0])
    plant.set_state(uav_pos_enu_m=com + (M_L / M) * L * n, load_pos_enu_m=com - (M_V / M) * L * n)
    return plant


def test_two_body_pendulum_small_oscillation_frequency() -> None:
    """Thrust m g along a fixed vertical body z: the centre of mass stays put and the cable
    direction q_c obeys l q̈_c = (f/m_v)(I − q_c q_cᵀ) e3 − l|q̇_c|² q_c,
    so ω² = f / (m_v l) = m g / (m_v l)."""
    theta0 = 0.02
    plant = _pendulum_plant(theta0)
    f = M * G
    omega = math.sqrt(f / (M_V * L))
    period = 2 * math.pi / omega * (1.0 + theta0**2 / 16.0)
    xs = []
    for _ in range(int(6 * period / plant.dt_s)):
        plant.step_wrench(f, (0.0, 0.0, 0.0))
        s = plant.state
        xs.append((s.t_s, s.uav_pos_enu_m[0] - s.load_pos_enu_m[0]))
    t = np.array([a for a, _ in xs])
    d = np.array([b for _, b in xs])
    # downward zero crossings, linearly interpolated
    idx = np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0]
    tc = t[idx] + (t[idx + 1] - t[idx]) * d[idx] / (d[idx] - d[idx + 1])
    measured = float(np.mean(np.diff(tc)))
    assert len(tc) >= 5
    assert measured == pytest.approx(period, rel=2e-5)
    com_z = plant.state.uav_pos_enu_m[2] * M_V + plant.state.load_pos_enu_m[2] * M_L
    assert com_z == pytest.approx(5.0 * M, abs=1e-9)


def test_energy_change_equals_thrust_work_in_taut_swinging() -> None:
    """No drag, constant vertical thrust 1.1 m g, large swing plus a torque-free tumble-free body:
    E(t) − E(0) = f e3·(T_v(t) − T_v(0)) over 10 s within 1e-9 J (E ≈ 40 J; measured ~1e-12 J)."""
    plant = _pendulum_plant(0.8)
    s0 = plant.state
    plant.set_state(uav_pos_enu_m=s0.uav_pos_enu_m, load_pos_enu_m=s0.load_pos_enu_m,
                    uav_vel_enu_m_s=(0.3, 0.4, 0.0), load_vel_enu_m_s=(0.3, -1.0, 0.0))
    s0 = plant.state
    assert s0.cable_taut
    e0 = _energy(s0)
    f = 1.1 * M * G
    worst = 0.0
    for _ in range(100):
        plant.step_wrench(f, (0.0, 0.0, 0.0), 100)
        s = plant.state
        assert s.cable_taut
        work = f * (s.uav_pos_enu_m[2] - s0.uav_pos_enu_m[2])
        worst = max(worst, abs(_energy(s) - e0 - work))
    assert s.t_s == pytest.approx(10.0)
    assert worst < 1e-9


def test_torque_free_rotation_keeps_rotational_energy_and_unit_quaternion() -> None:
    plant = Plant(P)
    w0 = (3.0, -2.0, 5.0)
    plant.set_state(uav_pos_enu_m=(0, 0, 50), load_pos_enu_m=(0, 0, 49.9), uav_omega_flu_rad_s=w0)
    J = np.array(P.inertia_diag_kg_m2)
    e0 = 0.5 * float(np.sum(J * np.square(w0)))
    h0 = float(np.linalg.norm(J * np.array(w0)))
    plant.step_wrench(0.0, (0.0, 0.0, 0.0), 2000)
    w = np.array(plant.state.uav_omega_flu_rad_s)
    assert 0.5 * float(np.sum(J * w * w)) == pytest.approx(e0, rel=1e-8)
    assert float(np.linalg.norm(J * w)) == pytest.approx(h0, rel=1e-8)
    assert float(np.linalg.norm(plant.state.uav_quat_wxyz)) == pytest.approx(1.0, abs=1e-14)


def test_slack_to_taut_jerk_conserves_momentum_and_loses_the_predicted_energy() -> None:
    """UAV hovering (f = m_v g, so it moves uniformly) and flying away from a falling load with the
    cable slack: the impact time and velocities are analytic. Through the jerk, momentum follows
    the external forces exactly and the kinetic energy drops by ½ μ (Δv·n)²."""
    p0, v0 = np.array([0.0, 0.0, 5.0]), np.array([1.2, 0.0, 0.3])
    pl0, vl0 = np.array([0.1, 0.05, 5.0]), np.zeros(3)
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=p0, load_pos_enu_m=pl0, uav_vel_enu_m_s=v0, load_vel_enu_m_s=vl0)
    f = M_V * G

    def rel(t: float) -> np.ndarray:
        return (p0 + v0 * t) - (pl0 + vl0 * t + np.array([0, 0, -0.5 * G * t * t]))

    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.linalg.norm(rel(mid)) < L else (lo, mid)
    t_imp = 0.5 * (lo + hi)
    n = rel(t_imp) / L
    dvn = float(np.dot(v0 - (vl0 + np.array([0, 0, -G * t_imp])), n))
    assert dvn > 0.1
    predicted_loss = 0.5 * MU * dvn * dvn

    e0 = _energy(plant.state)
    mom0 = _momentum(plant.state)
    plant.step_wrench(f, (0.0, 0.0, 0.0), 600)
    s = plant.state
    events = [t for t, k in plant.event_log if k == "taut"]
    assert len(events) == 1 and events[0] == pytest.approx(t_imp, abs=1e-9)
    assert s.cable_taut
    # momentum: dP/dt = f e3 − m g e3 throughout (the impulse is internal)
    assert_allclose(_momentum(s), mom0 + np.array([0, 0, (f - M * G) * s.t_s]), atol=1e-9)
    # energy: E − W is constant except for the jump at the impact
    work = f * (s.uav_pos_enu_m[2] - p0[2])
    assert _energy(s) - work - e0 == pytest.approx(-predicted_loss, abs=1e-8)


_vec = st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3)


@settings(max_examples=60, deadline=None)
@given(v=_vec, vl=_vec, n=_vec)
def test_jerk_impulse_conserves_momentum_and_removes_the_separating_speed(v, vl, n) -> None:
    """Any straight-cable state: with a separating relative velocity the impulse keeps the total
    momentum, zeroes (v − v_l)·n and costs exactly ½ μ ((v − v_l)·n)² of kinetic energy; with an
    approaching one nothing happens and the cable is slack."""
    nv = np.array(n)
    if np.linalg.norm(nv) < 1e-3:
        return
    nv /= np.linalg.norm(nv)
    v0, vl0 = np.array(v), np.array(vl)
    e = float(np.dot(v0 - vl0, nv))
    load = np.array([0.0, 0.0, 10.0])
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=load + L * nv, load_pos_enu_m=load, uav_vel_enu_m_s=v0,
                    load_vel_enu_m_s=vl0)
    s = plant.state
    v1, vl1 = np.array(s.uav_vel_enu_m_s), np.array(s.load_vel_enu_m_s)
    assert_allclose(M_V * v1 + M_L * vl1, M_V * v0 + M_L * vl0, atol=1e-12)
    if e > 0:
        assert abs(float(np.dot(v1 - vl1, nv))) < 1e-12
    elif e < -1e-12:  # approaching: no impulse, the cable is slack
        assert not s.cable_taut
        assert_allclose(v1, v0, atol=0)
        assert_allclose(vl1, vl0, atol=0)
    ke0 = 0.5 * (M_V * v0 @ v0 + M_L * vl0 @ vl0)
    ke1 = 0.5 * (M_V * v1 @ v1 + M_L * vl1 @ vl1)
    loss = 0.5 * MU * e * e if e > 0 else 0.0
    assert ke0 - ke1 == pytest.approx(loss, abs=1e-12)


def test_constraint_drift_stays_below_1e_6_l() -> None:
    """Hard manoeuvring while taut (large swings, rotation, varying thrust) for 10 s."""
    plant = _pendulum_plant(1.0)
    rng = np.random.default_rng(3)
    for _ in range(100):
        f = float(rng.uniform(0.9, 1.6)) * M * G
        tq = tuple(float(v) for v in rng.uniform(-0.01, 0.01, 3))
        plant.step_wrench(f, tq, 100)
        s = plant.state
        if not s.cable_taut:
            break
        d = math.dist(s.uav_pos_enu_m, s.load_pos_enu_m)
        assert abs(d - L) < 1e-12
        rel_v = np.array(s.uav_vel_enu_m_s) - np.array(s.load_vel_enu_m_s)
        assert abs(float(np.dot(rel_v, np.array(s.uav_pos_enu_m) - np.array(s.load_pos_enu_m)))) < 1e-12
    assert plant.max_constraint_drift_m < 1e-6 * L


def test_lift_from_the_ground_through_the_inner_loop() -> None:
    """The paper's start (UAV on the ground at (l/2, 0, 0), load at the origin, cable slack), then a
    level climb at 1.15 × MPC_THR_HOVER: take-off, the cable snaps taut (the jerk lifts the load),
    and the pair climbs together with the constraint held."""
    from sitl_sim.plant.inner_loop import InnerLoopSim

    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(L / 2, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))
    loop = InnerLoopSim(plant)
    loop.step_attitude((1, 0, 0, 0), 1.15 * loop.thrust_curve.hover_thrust_norm, 3.0)
    kinds = [k for _, k in plant.event_log if k != "slack"]
    assert kinds[:3] == ["uav_takeoff", "taut", "load_liftoff"]
    t_off = next(t for t, k in plant.event_log if k == "uav_takeoff")
    # rotors start at rest: take-off once the lagged thrust passes m_v g (u_hover/u = 1/1.15)
    t_pred = -P.motor_time_constant_s * math.log(1.0 - 1.0 / 1.15)
    assert t_off == pytest.approx(t_pred, abs=2e-3)
    s = plant.state
    assert s.cable_taut and not s.load_on_ground and not s.uav_on_ground
    assert s.load_pos_enu_m[2] > 1.0 and s.uav_pos_enu_m[2] > s.load_pos_enu_m[2]
    assert plant.max_constraint_drift_m < 1e-6 * L


def test_lowering_the_load_onto_the_ground_slackens_the_cable() -> None:
    """Pair descending at 0.2 m/s, load 5 cm up: the load stops on touching the ground (the cable
    cannot push, so the UAV keeps its velocity), the cable goes slack and the load rests."""
    plant = Plant(P)
    vz = -0.2
    plant.set_state(uav_pos_enu_m=(0, 0, 0.05 + L), load_pos_enu_m=(0, 0, 0.05), uav_vel_enu_m_s=(0, 0, vz),
                    load_vel_enu_m_s=(0, 0, vz))
    f = M * G  # the pair descends uniformly while taut
    plant.step_wrench(f, (0, 0, 0), 300)
    t_touch = 0.05 / -vz
    ev = [(t, k) for t, k in plant.event_log if k in ("load_touchdown", "slack")]
    assert ev[0][1] == "load_touchdown" and ev[0][0] == pytest.approx(t_touch, abs=1e-9)
    s = plant.state
    assert s.load_on_ground and not s.cable_taut
    assert s.load_pos_enu_m == (0.0, 0.0, 0.0) and s.load_vel_enu_m_s == (0.0, 0.0, 0.0)
    # the UAV, now alone with thrust m g, accelerates up at m_l g / m_v from the touchdown on
    dt_after = s.t_s - t_touch
    assert s.uav_vel_enu_m_s[2] == pytest.approx(vz + M_L * G / M_V * dt_after, abs=1e-9)


def test_linear_drag_gives_the_terminal_velocity() -> None:
    from sitl_sim.plant.params import vehicle_from_mapping

    data = {f: getattr(P, f) for f in P.__dataclass_fields__}
    data["inertia_diag_kg_m2"] = list(P.inertia_diag_kg_m2)
    data["uav_drag_coeff_n_s_m"] = 0.7
    data["load_drag_coeff_n_s_m"] = 0.05
    p = vehicle_from_mapping(data, "drag.yaml")
    plant = Plant(p)
    plant.set_state(uav_pos_enu_m=(0, 0, 500.0), load_pos_enu_m=(0, 0, 499.8))
    plant.step_wrench(0.0, (0, 0, 0), 10000)  # 10 s ≫ m/c = 1 s
    s = plant.state
    # both bodies fall at m g / c = 9.81 m/s (same m/c, so the cable stays slack)
    assert s.uav_vel_enu_m_s[2] == pytest.approx(-G, rel=1e-4)
    assert s.load_vel_enu_m_s[2] == pytest.approx(-G, rel=1e-4)
    assert s.uav_vel_enu_m_s[2] == pytest.approx(-G * (1 - math.exp(-10.0)), rel=1e-9)


def test_cable_cut_frees_the_load() -> None:
    plant = Plant(P)
    per = M * G / 4
    plant.set_state(uav_pos_enu_m=(0, 0, 10.3), load_pos_enu_m=(0, 0, 10.0), rotor_thrust_n=(per,) * 4)
    plant.cut_cable()
    plant.step_rotors((per / P.max_thrust_per_rotor_n,) * 4, 500)
    s = plant.state
    assert not s.cable_taut and s.cable_cut
    assert s.load_pos_enu_m[2] == pytest.approx(10.0 - 0.5 * G * 0.25, abs=1e-10)
    assert s.uav_vel_enu_m_s[2] == pytest.approx(M_L * G / M_V * 0.5, rel=1e-9)


def test_set_state_rejects_impossible_states() -> None:
    plant = Plant(P)
    with pytest.raises(ValueError, match="exceeds the cable length"):
        plant.set_state(uav_pos_enu_m=(0, 0, 1), load_pos_enu_m=(0, 0, 0.5))
    with pytest.raises(ValueError, match="below the ground"):
        plant.set_state(uav_pos_enu_m=(0, 0, -0.1), load_pos_enu_m=(0, 0, 0))


def _disturbed_run(seed: int, steps_per_call: int = 100, white_alone: bool = False) -> list[PlantState]:
    rng = np.random.default_rng(seed)
    white = WhiteNoiseDisturbance((0.3, 0.3, 0.3), (0.002, 0.002, 0.002))
    dist = white if white_alone else SumDisturbance(
        white, GustDisturbance(rate_hz=2.0, peak_force_n=1.0, duration_s=0.3, vertical_fraction=0.2))
    plant = Plant(P, rng=rng, disturbance=dist)
    per = M * G / 4
    plant.set_state(uav_pos_enu_m=(0, 0, 10.3), load_pos_enu_m=(0, 0, 10.0), rotor_thrust_n=(per,) * 4)
    out = []
    for k in range(1, 1000 // steps_per_call + 1):
        plant.step_rotors((per / P.max_thrust_per_rotor_n,) * 4, steps_per_call)
        if (k * steps_per_call) % 100 == 0:  # a snapshot every 100 steps
            out.append(plant.state)
    return out


def test_determinism_with_the_same_seed() -> None:
    a, b, c = _disturbed_run(7), _disturbed_run(7), _disturbed_run(8)
    assert a == b
    assert a != c
    assert a[-1].uav_pos_enu_m != (0.0, 0.0, 10.3)  # the disturbance acted


@pytest.mark.parametrize("white_alone", [False, True])
def test_disturbed_run_does_not_depend_on_how_the_steps_are_split(white_alone: bool) -> None:
    """Samples are drawn per step in step order, whether the plant is stepped 1 or 100 at a time
    (the white noise through its block sampler, the gusts one call per step)."""
    one = _disturbed_run(3, 1, white_alone)
    hundred = _disturbed_run(3, 100, white_alone)
    assert len(one) == len(hundred) == 10
    for a, b in zip(one, hundred):
        assert_allclose(a.uav_pos_enu_m, b.uav_pos_enu_m, rtol=0, atol=1e-12)
        assert_allclose(a.load_vel_enu_m_s, b.load_vel_enu_m_s, rtol=0, atol=1e-12)
