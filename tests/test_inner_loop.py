"""The PX4-like inner loop: thrust curve, mixer, gains, step responses within documented bounds."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from sitl_sim.plant import _kernels as K
from sitl_sim.plant.inner_loop import (
    PX4_STOCK_GAINS,
    InnerLoopGains,
    InnerLoopSim,
    ThrustCurve,
    attitude_rate_setpoint,
    mix_normalised,
)
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.physics import Plant
from sitl_sim.plant.step_response import attitude_step_response, rate_step_response

P = load_vehicle()
G = P.g_m_s2


def test_thrust_curve_is_linear_and_publishes_mpc_thr_hover() -> None:
    tc = ThrustCurve(P)
    assert tc.hover_thrust_norm == pytest.approx(P.m_v_kg * G / (4 * P.max_thrust_per_rotor_n))
    assert tc.norm_to_newton(tc.hover_thrust_norm) == pytest.approx(P.m_v_kg * G)
    assert tc.norm_to_newton(0.5) == pytest.approx(0.5 * P.max_total_thrust_n)
    assert tc.newton_to_norm(tc.norm_to_newton(0.3)) == pytest.approx(0.3)
    assert tc.newton_to_norm(1e6) == 1.0 and tc.norm_to_newton(-1.0) == 0.0
    assert tc.hover_thrust_norm_with_load(P.m_l_kg) == pytest.approx(P.m_total_kg * G / P.max_total_thrust_n)
    # the companion can rebuild the curve from MPC_THR_HOVER and the vehicle mass alone
    assert P.m_v_kg * G / tc.hover_thrust_norm == pytest.approx(tc.max_total_thrust_n)


def test_gains_round_trip_through_px4_parameter_names() -> None:
    g = InnerLoopGains(MC_ROLLRATE_P=0.2, MC_YAW_P=3.0)
    d = g.as_params()
    assert d["MC_ROLLRATE_P"] == 0.2 and d["MC_PITCH_P"] == 12.0 and "MC_RR_INT_LIM" in d
    assert InnerLoopGains.from_params(d) == g
    with pytest.raises(KeyError, match="MC_FOO"):
        InnerLoopGains.from_params({"MC_FOO": 1.0})


def test_mixer_allocates_thrust_and_torque_and_stays_in_range() -> None:
    assert mix_normalised(0.4, (0.0, 0.0, 0.0)) == (0.4, 0.4, 0.4, 0.4)
    u = mix_normalised(0.5, (0.1, 0.0, 0.0))
    k = 0.1 / math.sqrt(2)
    assert_allclose(u, (0.5 - k, 0.5 + k, 0.5 + k, 0.5 - k))
    # positive roll torque on the plant from this allocation (FLU: +x)
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(0, 0, 5), load_pos_enu_m=(0, 0, 4.8), rotor_thrust_n=[c * 4.6 for c in u])
    plant.step_rotors(u, 1)
    w = plant.state.uav_omega_flu_rad_s
    assert w[0] > 0 and abs(w[1]) < 1e-9 and abs(w[2]) < 1e-9
    # near full thrust the thrust is lowered so the roll/pitch torque is kept exactly
    u = mix_normalised(0.95, (0.2, -0.1, 0.0))
    assert max(u) == pytest.approx(1.0) and min(u) >= 0.0
    diff_roll = (-u[0] + u[1] + u[2] - u[3]) / 4
    assert diff_roll == pytest.approx(0.2 / math.sqrt(2))
    # yaw is what gives way when there is no room
    u = mix_normalised(0.99, (0.0, 0.0, 1.0))
    assert all(0.0 <= c <= 1.0 for c in u)
    for thr in (0.0, 0.2, 1.0):
        for tq in ((2.0, 2.0, 2.0), (-1.0, 0.3, -5.0)):
            assert all(0.0 <= c <= 1.0 for c in mix_normalised(thr, tq))


_K_MIX = 1.0 / math.sqrt(2.0)


def _allocated(u: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Invert the quad-X allocation: (thrust, roll, pitch, yaw) normalised demands that u realises."""
    thrust = sum(u) / 4
    roll = (-u[0] + u[1] + u[2] - u[3]) / (4 * _K_MIX)
    pitch = (-u[0] + u[1] - u[2] + u[3]) / (4 * _K_MIX)
    yaw = (-u[0] - u[1] + u[2] + u[3]) / (4 * _K_MIX)
    return thrust, roll, pitch, yaw


def test_mixer_keeps_thrust_and_torque_direction_when_roll_pitch_alone_saturate() -> None:
    # engineer F's report: this demand used to switch all four motors off
    u = mix_normalised(0.4, (-1.0, -0.6, 0.0))
    assert all(0.0 <= c <= 1.0 for c in u)
    thrust, roll, pitch, yaw = _allocated(u)
    assert thrust == pytest.approx(0.4, abs=1e-12)  # airmode off: thrust not raised, not lowered here
    assert roll < 0 and pitch < 0 and yaw == pytest.approx(0.0, abs=1e-12)
    assert pitch / roll == pytest.approx(0.6, rel=1e-12)  # direction kept, magnitude scaled
    assert min(u) == pytest.approx(0.0, abs=1e-12)  # scaled exactly to the bottom of the range
    # near full thrust the thrust is lowered to the centre and roll/pitch fill the whole range
    u = mix_normalised(0.9, (1.5, 0.5, 0.0))
    thrust, roll, pitch, _ = _allocated(u)
    assert thrust == pytest.approx(0.5, abs=1e-12)
    assert max(u) == pytest.approx(1.0) and min(u) == pytest.approx(0.0, abs=1e-12)
    assert roll > 0 and pitch / roll == pytest.approx(1 / 3, rel=1e-12)
    # with thrust below the centre it is kept (never raised) and roll/pitch fit above 0
    u = mix_normalised(0.1, (2.0, 0.0, 0.0))
    assert _allocated(u)[0] == pytest.approx(0.1, abs=1e-12) and min(u) == pytest.approx(0.0, abs=1e-12)
    # zero thrust: no torque either (airmode off)
    assert mix_normalised(0.0, (1.0, 1.0, 0.0)) == (0.0, 0.0, 0.0, 0.0)


def test_mixer_leaves_unsaturated_demands_unchanged_and_stays_in_range() -> None:
    rng = np.random.default_rng(7)
    n_free = 0
    for _ in range(3000):
        thr = float(rng.uniform(-0.2, 1.2))
        tq = rng.normal(0.0, float(rng.choice((0.1, 0.3, 1.0))), 3)
        u = mix_normalised(thr, tq)
        assert all(0.0 <= c <= 1.0 for c in u)
        r, p, y = (float(v) for v in tq)
        lin = (thr + _K_MIX * (-r - p - y), thr + _K_MIX * (r + p - y),
               thr + _K_MIX * (r - p + y), thr + _K_MIX * (-r + p + y))
        if all(0.0 <= c <= 1.0 for c in lin):
            n_free += 1
            assert_allclose(u, lin, rtol=0, atol=1e-15)
        else:
            # saturated: roll/pitch are scaled, never reversed, and thrust is never raised
            t_a, r_a, p_a, y_a = _allocated(u)
            assert t_a <= max(0.0, min(1.0, thr)) + 1e-12
            assert r_a * r >= -1e-12 and p_a * p >= -1e-12 and y_a * y >= -1e-12
            if abs(r) > 1e-3 and abs(p) > 1e-3 and abs(r_a) > 1e-6:
                assert p_a / r_a == pytest.approx(p / r, rel=1e-9)
    assert n_free > 300  # the random set holds enough unsaturated demands to mean something


def test_mixer_numba_and_python_paths_agree_exactly() -> None:
    rng = np.random.default_rng(11)
    cases = [(float(rng.uniform(-0.2, 1.2)), *(float(v) for v in rng.normal(0.0, 0.8, 3)))
             for _ in range(500)]
    cases.append((0.4, -1.0, -0.6, 0.0))
    here = [mix_normalised(c[0], c[1:]) for c in cases]
    # the same kernel run as plain Python in this process (numba keeps it as py_func) ...
    py = getattr(K.mix, "py_func", K.mix)
    out = np.zeros(4)
    for c, u in zip(cases, here, strict=True):
        py(*c, out)
        assert tuple(out.tolist()) == u
    # ... and in a fresh process with SITL_SIM_NO_JIT=1 (the documented pure-Python switch)
    code = ("import json, sys; from sitl_sim.plant.inner_loop import mix_normalised; "
            "from sitl_sim.plant import _kernels as K; assert not K.JIT; "
            "cs = json.load(sys.stdin); print(json.dumps([mix_normalised(c[0], c[1:]) for c in cs]))")
    env = dict(os.environ, SITL_SIM_NO_JIT="1")
    res = subprocess.run([sys.executable, "-c", code], input=json.dumps(cases), capture_output=True,
                         text=True, env=env, timeout=60, check=True)
    assert [tuple(u) for u in json.loads(res.stdout)] == here


def test_attitude_law_is_the_quaternion_error_with_roll_pitch_priority() -> None:
    g = InnerLoopGains()
    q = (1.0, 0.0, 0.0, 0.0)
    a = math.radians(10)
    sp = attitude_rate_setpoint(q, (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0), g)
    assert_allclose(sp, (2 * math.sin(a / 2) * g.MC_ROLL_P, 0.0, 0.0), atol=1e-12)
    # pure yaw error: rate = MC_YAW_P · (its share of the error), i.e. the yaw weight is compensated
    sp = attitude_rate_setpoint(q, (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)), g)
    w = g.MC_YAW_WEIGHT
    expected = 2 * math.sin(w * a / 2) * g.MC_YAW_P / w
    assert_allclose(sp, (0.0, 0.0, expected), atol=1e-12)


def test_hover_through_the_inner_loop_at_the_published_thrust() -> None:
    plant = Plant(P)
    per = P.m_total_kg * G / 4
    plant.set_state(uav_pos_enu_m=(0, 0, 2.3), load_pos_enu_m=(0, 0, 2.0), rotor_thrust_n=(per,) * 4)
    loop = InnerLoopSim(plant)
    assert loop.plant is plant
    loop.step_attitude((1, 0, 0, 0), loop.thrust_curve.hover_thrust_norm_with_load(P.m_l_kg), 3.0)
    s = plant.state
    assert s.t_s == pytest.approx(3.0)
    assert_allclose(s.uav_pos_enu_m, (0, 0, 2.3), atol=1e-9)
    assert_allclose(s.uav_quat_wxyz, (1, 0, 0, 0), atol=1e-12)
    assert s.cable_tension_n == pytest.approx(P.m_l_kg * G, rel=1e-9)


def test_a_rate_feed_forward_is_not_kept_by_the_next_setpoint_without_one() -> None:
    """step_attitude without a feed-forward flies as with an explicit zero one, also right after
    a step with a feed-forward, and a changed physics step changes the step count."""
    def flown(later_ff: tuple[float, float, float] | None) -> tuple[float, ...]:
        plant = Plant(P)
        plant.set_state(uav_pos_enu_m=(0, 0, 2.3), load_pos_enu_m=(0, 0, 2.0))
        loop = InnerLoopSim(plant)
        thr = loop.thrust_curve.hover_thrust_norm_with_load(P.m_l_kg)
        loop.step_attitude((1, 0, 0, 0), thr, 0.01, (0.5, -0.2, 0.1))
        for _ in range(20):
            if later_ff is None:
                loop.step_attitude((1, 0, 0, 0), thr, 0.01)
            else:
                loop.step_attitude((1, 0, 0, 0), thr, 0.01, later_ff)
        return plant.kinematics

    assert flown(None) == flown((0.0, 0.0, 0.0))
    assert flown(None) != flown((0.5, -0.2, 0.1))
    plant = Plant(P)
    loop = InnerLoopSim(plant)
    loop.step_attitude((1, 0, 0, 0), 0.4, 0.01)
    assert plant.t_s == pytest.approx(0.01)
    plant.dt_s = 0.002
    loop.step_attitude((1, 0, 0, 0), 0.4, 0.01)
    assert plant.t_s == pytest.approx(0.02)


# Documented bounds (docs/physics.md "Inner loop"): measured values in the comments.
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_roll_pitch_attitude_step_response(axis: str) -> None:
    r = attitude_step_response(P, axis, math.radians(10.0))
    assert 0.10 <= r.rise_time_s <= 0.15  # measured 0.128–0.146 s (PX4 stock gains: 0.22–0.24 s)
    # the real PX4 on the same physics: roll 0.140 s, 1.2 % (docs/px4_fidelity.md)
    assert r.overshoot_frac <= 0.03  # measured 0.09–1.5 %
    assert r.settling_time_s <= 0.25  # measured 0.201–0.233 s (±5 %)
    assert r.final_error_frac <= 0.01
    assert r.cross_axis_peak_rad <= math.radians(0.1)


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_tuned_defaults_are_faster_than_px4_stock_and_keep_a_gain_margin(axis: str) -> None:
    stock = attitude_step_response(P, axis, math.radians(10.0), PX4_STOCK_GAINS)
    tuned = attitude_step_response(P, axis, math.radians(10.0))
    assert tuned.rise_time_s < 0.65 * stock.rise_time_s  # measured 0.59–0.61 ×
    # rate gains raised by a tenth (MC_*RATE_K = 1.1): still a settling step. The margin is
    # small: with PX4's D term on the derivative of the 40 Hz-filtered gyro (what the real PX4
    # does, sample by sample: sitl_sim.hil.rate_trace) the roll rate loop rings at ~16 Hz at
    # K = 1 already, as PX4 does, and at K = 1.15 no longer settles within 1 s (K 1.5 did on the
    # earlier model, K 6 on the 1 ms loop on the true rate)
    k11 = replace(InnerLoopGains(), MC_ROLLRATE_K=1.1, MC_PITCHRATE_K=1.1)
    r = rate_step_response(P, axis, 1.0, k11, duration_s=1.0)
    assert r.overshoot_frac <= 0.45 and r.settling_time_s <= 0.95  # measured 22–39 %, 0.19–0.86 s
    # the defaults are inside PX4's parameter ranges
    g = InnerLoopGains()
    assert 0.01 <= g.MC_ROLLRATE_P <= 0.5 and 0.01 <= g.MC_PITCHRATE_P <= 0.5
    assert 0.0 <= g.MC_ROLLRATE_D <= 0.01 and 0.0 <= g.MC_PITCHRATE_D <= 0.01
    assert 0.0 <= g.MC_ROLL_P <= 12.0 and 0.0 <= g.MC_PITCH_P <= 12.0


def test_yaw_attitude_step_response() -> None:
    r = attitude_step_response(P, "yaw", math.radians(30.0))
    assert 0.35 <= r.rise_time_s <= 0.60  # measured 0.47 s
    assert r.overshoot_frac <= 0.08  # measured 3 %
    assert r.final_error_frac <= 0.02


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw"])
def test_rate_step_response(axis: str) -> None:
    r = rate_step_response(P, axis, 1.0)
    yaw = axis == "yaw"
    assert r.rise_time_s <= (0.30 if yaw else 0.05)  # measured 17–22 ms roll/pitch, 0.23 s yaw
    # roll/pitch overshoot: PX4's 4 ms rate loop on a 40 Hz-filtered gyro, D on its derivative
    # (the real PX4 on the same physics: 30.5 %, rise 16 ms, docs/px4_fidelity.md); 17.8 % with
    # D on the unfiltered samples, 1.1 % on the old 1 ms loop
    assert r.overshoot_frac <= (0.10 if yaw else 0.35)  # measured 19.1 % pitch, 31.0 % roll, 4.8 % yaw
    # at 0.5 s: roll still rings (~16 Hz, as PX4), pitch and yaw in their PI tail
    assert r.final_error_frac <= (0.06 if yaw else 0.05)  # roll 3.6 %, pitch 1.1 %, yaw 4.8 %


def test_body_rate_feed_forward_and_integrator_freeze_on_the_ground() -> None:
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=(0.15, 0, 0), load_pos_enu_m=(0, 0, 0))
    loop = InnerLoopSim(plant)
    loop.step_attitude((math.cos(0.2), math.sin(0.2), 0, 0), 0.1, 1.0)  # on the ground: cannot tilt
    assert plant.state.uav_on_ground
    assert loop._int == [0.0, 0.0, 0.0]
    # in the air a feed-forward body rate adds to the attitude law's setpoint
    plant.set_state(uav_pos_enu_m=(0, 0, 5.3), load_pos_enu_m=(0, 0, 5.0),
                    rotor_thrust_n=(P.m_total_kg * G / 4,) * 4)
    loop.reset()
    loop.step_attitude((1, 0, 0, 0), loop.thrust_curve.hover_thrust_norm_with_load(P.m_l_kg), 0.001,
                       body_rate_ff_flu_rad_s=(0.0, 0.5, 0.0))
    assert loop.last_rate_sp_flu_rad_s == pytest.approx((0.0, 0.5, 0.0), abs=1e-9)


def test_duration_is_rounded_to_physics_steps_and_validated() -> None:
    plant = Plant(P)
    loop = InnerLoopSim(plant)
    loop.step_rates((0, 0, 0), 0.0, 0.0104)
    assert plant.state.t_s == pytest.approx(0.010)
    with pytest.raises(ValueError):
        loop.step_rates((0, 0, 0), 0.0, -1.0)
    with pytest.raises(ValueError):
        loop.step_attitude((0, 0, 0, 0), 0.5, 0.01)
