"""State intake: MAVLink messages (encoded and parsed by pymavlink) → CargoState in ENU/FLU."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.quaternion import Quaternion
from companion.link import boundary
from companion.link.intake import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED, StateIntake

NAN = float("nan")


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def wire(msg, sysid=1, compid=1):
    """Encode like an autopilot would and parse back: real pymavlink message objects."""
    tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    rx = mavlink.MAVLink(None)
    (out,) = rx.parse_buffer(msg.pack(tx))
    return out


def att(q_ned_frd, rates_frd=(0.0, 0.0, 0.0), t_ms=0):
    return wire(mavlink.MAVLink_attitude_quaternion_message(t_ms, *q_ned_frd, *rates_frd, [0, 0, 0, 0]))


def lpos(p_ned, v_ned, t_ms=0):
    return wire(mavlink.MAVLink_local_position_ned_message(t_ms, *p_ned, *v_ned))


def odom(
    p_ned, v, q=(1.0, 0.0, 0.0, 0.0), child=MAV_FRAME_LOCAL_NED, t_us=0, compid=197, rates=(0.0, 0.0, 0.0)
):
    m = mavlink.MAVLink_odometry_message(
        t_us,
        MAV_FRAME_LOCAL_NED,
        child,
        *p_ned,
        list(q),
        *v,
        *rates,
        [NAN] + [0.0] * 20,
        [NAN] + [0.0] * 20,
        0,
        6,
        100,
    )
    return wire(m, compid=compid)


def test_no_state_until_every_source_arrived_then_enu():
    clk = Clock()
    it = StateIntake(load_compid=197, clock=clk)
    q_enu = Quaternion.from_euler_zyx(0.1, 0.2, 0.3).as_tuple()
    assert it.handle(att(boundary.quat_enu_flu_to_ned_frd(q_enu), (0.1, 0.2, 0.3), t_ms=1000)) == "attitude"
    assert it.state() is None
    assert it.handle(lpos((2.0, 1.0, -3.0), (0.2, 0.1, -0.3), t_ms=1000)) == "position"
    assert it.state() is None
    assert it.handle(odom((2.0, 1.0, -2.7), (0.0, 0.0, 0.0), t_us=1_000_000)) == "load"
    s = it.state()
    assert s is not None
    assert s.t_s == pytest.approx(1.0)
    assert s.uav_pos_enu_m == pytest.approx((1.0, 2.0, 3.0))
    assert s.uav_vel_enu_m_s == pytest.approx((0.1, 0.2, 0.3))
    assert s.load_pos_enu_m == pytest.approx((1.0, 2.0, 2.7))
    assert abs(sum(a * b for a, b in zip(s.uav_quat_wxyz, q_enu))) == pytest.approx(1.0)
    assert s.uav_omega_flu_rad_s == pytest.approx((0.1, -0.2, -0.3))
    cable = it.cable
    assert cable is not None
    assert cable.dir_enu == pytest.approx((0.0, 0.0, 1.0))
    assert cable.length_m == pytest.approx(0.3)
    assert cable.swing_deg == pytest.approx(0.0, abs=1e-6)


def test_vehicle_odometry_body_velocity_is_rotated_into_ned():
    it = StateIntake(load_compid=197, clock=Clock())
    # yaw 90 deg in NED: facing east; moving forward at 1 m/s = east 1 m/s = ENU (1, 0, 0)
    q_ned = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    assert it.handle(
        odom((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), q=q_ned, child=MAV_FRAME_BODY_FRD, compid=1)
    ) == ("vehicle_odometry")
    it.handle(odom((0.0, 0.0, -0.7), (0.0, 0.0, 0.0)))
    s = it.state()
    assert s is not None
    assert s.uav_vel_enu_m_s == pytest.approx((1.0, 0.0, 0.0), abs=1e-6)
    assert s.uav_pos_enu_m == pytest.approx((0.0, 0.0, 1.0))
    # identity in ENU = facing east: same rotation
    assert abs(s.uav_quat_wxyz[0]) == pytest.approx(1.0, abs=1e-9)


def test_load_component_filter_and_other_systems_ignored():
    it = StateIntake(load_compid=197, clock=Clock())
    assert it.handle(odom((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), compid=42)) is None
    assert it.handle(wire(mavlink.MAVLink_local_position_ned_message(0, 1, 1, 1, 0, 0, 0), sysid=2)) is None
    assert not it.has_load
    any_load = StateIntake(load_compid=None, clock=Clock())
    assert any_load.handle(odom((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), compid=42)) == "load"


def test_nan_and_zero_quaternions_are_rejected():
    it = StateIntake(clock=Clock())
    assert it.handle(att((NAN, 0.0, 0.0, 1.0))) is None
    assert it.handle(att((0.0, 0.0, 0.0, 0.0))) is None
    assert it.handle(lpos((NAN, 0.0, 0.0), (0.0, 0.0, 0.0))) is None
    assert it.handle(odom((0.0, NAN, 0.0), (0.0, 0.0, 0.0))) is None
    assert it.rejected == 4
    assert it.counts == {"attitude": 0, "position": 0, "load": 0}


def test_staleness_per_source_on_the_receiver_clock():
    clk = Clock()
    it = StateIntake(load_compid=197, clock=clk)
    assert all(math.isinf(v) for v in it.staleness_s().values())
    it.handle(att((1.0, 0.0, 0.0, 0.0)))
    clk.t += 0.1
    it.handle(lpos((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    clk.t += 0.2
    it.handle(odom((0.0, 0.0, 0.3), (0.0, 0.0, 0.0)))
    clk.t += 0.05
    st = it.staleness_s()
    assert st["attitude"] == pytest.approx(0.35)
    assert st["position"] == pytest.approx(0.25)
    assert st["load"] == pytest.approx(0.05)


def test_positions_sampled_at_different_times_are_aligned():
    it = StateIntake(load_compid=197, clock=Clock())
    it.handle(att((1.0, 0.0, 0.0, 0.0), t_ms=2000))
    it.handle(lpos((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), t_ms=2000))  # north 1 m/s
    # load measured 20 ms earlier, moving north at 1 m/s too: aligned it is 0.02 m further north
    it.handle(odom((-0.02, 0.0, -0.7), (1.0, 0.0, 0.0), t_us=1_980_000))
    s = it.state()
    assert s.load_pos_enu_m == pytest.approx((0.0, 0.0, 0.7), abs=1e-6)  # float32 on the wire
    assert it.cable.dir_enu == pytest.approx((0.0, 0.0, 1.0), abs=1e-6)


def test_cable_rate_filter_lag_is_as_documented():
    """A pendulum swinging slowly: the filtered rate matches the true rate delayed by the
    documented lag dt·e^(−dt/τ)/(1 − e^(−dt/τ)) + dt/2 (≈ τ when dt ≪ τ)."""
    tau, dt, length = 0.02, 0.01, 0.3
    it = StateIntake(load_compid=197, cable_rate_tau_s=tau, clock=Clock())
    amp, w = 0.2, 2.0  # rad, rad/s
    errs_delayed, errs_now = [], []
    for k in range(400):
        t = k * dt
        th = amp * math.sin(w * t)
        thd = amp * w * math.cos(w * t)
        # UAV fixed at 1 m up; the load hangs at angle th in the east-up plane
        load_enu = (-length * math.sin(th), 0.0, 1.0 - length * math.cos(th))
        load_vel = (-length * math.cos(th) * thd, 0.0, length * math.sin(th) * thd)
        it.handle(att((1.0, 0.0, 0.0, 0.0), t_ms=round(t * 1000)))
        it.handle(lpos((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), t_ms=round(t * 1000)))
        it.handle(
            odom(boundary.pos_enu_to_ned(load_enu), boundary.vel_enu_to_ned(load_vel), t_us=round(t * 1e6))
        )
        if k < 100:
            continue
        # q_c = (sin th, 0, cos th): its x rate is cos(th) th_dot
        rate_x = it.cable.rate_enu_1_s[0]
        lag = dt * math.exp(-dt / tau) / (1 - math.exp(-dt / tau)) + dt / 2
        thl = amp * math.sin(w * (t - lag))
        true_delayed = math.cos(thl) * amp * w * math.cos(w * (t - lag))
        errs_delayed.append(abs(rate_x - true_delayed))
        errs_now.append(abs(rate_x - math.cos(th) * thd))
        assert it.cable.rate_kin_1_s[0] == pytest.approx(math.cos(th) * thd, abs=1e-6)
    assert max(errs_delayed) < 0.05 * max(errs_now)
    assert max(errs_delayed) < 5e-4
