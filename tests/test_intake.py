"""State intake: MAVLink messages (encoded and parsed by pymavlink) → CargoState in ENU/FLU."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.algebra.quaternion import Quaternion
from companion.link import boundary
from companion.link.intake import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED, LoadChecks, StateIntake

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


def _pendulum_load(t: float, length: float, amp: float = 0.2, w: float = 2.0):
    th = amp * math.sin(w * t)
    thd = amp * w * math.cos(w * t)
    pos = (-length * math.sin(th), 0.0, 1.0 - length * math.cos(th))
    vel = (-length * math.cos(th) * thd, 0.0, length * math.sin(th) * thd)
    return pos, vel


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spoofed_load_is_rejected_and_cannot_refresh_or_poison_the_genuine_stream(seed: int):
    """A spoofer with the load's own ids (sysid 1, compid 197) interleaves samples: 1.5 m off,
    on the cable sphere but swung 60°, with a future timestamp, or replaying old samples. The
    genuine 100 Hz stream stays accepted throughout and alone sets staleness and swing."""
    import random

    rng = random.Random(seed)
    clk = Clock()
    length, dt = 1.0, 0.01
    it = StateIntake(load_compid=197, clock=clk, load_checks=LoadChecks(cable_length_m=length))
    spoofs = {"far": 0, "swung": 0, "future": 0, "replay": 0}
    rejected_before = 0
    history = []
    for k in range(300):
        t = k * dt
        clk.t = 100.0 + t
        it.handle(att((1.0, 0.0, 0.0, 0.0), t_ms=round(t * 1000)))
        it.handle(lpos((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), t_ms=round(t * 1000)))
        pos, vel = _pendulum_load(t, length)
        history.append((pos, vel, t))
        assert (
            it.handle(odom(boundary.pos_enu_to_ned(pos), boundary.vel_enu_to_ned(vel), t_us=round(t * 1e6)))
            == "load"
        )
        if k < 5:
            continue
        kind = rng.choice(list(spoofs))
        ts = t + 0.004
        if kind == "far":
            sp = (pos[0] + 1.5, pos[1], pos[2])
        elif kind == "swung":
            sp = (-length * math.sin(math.radians(60)), 0.0, 1.0 - length * math.cos(math.radians(60)))
        elif kind == "future":
            sp, ts = pos, t + 5.0
        else:
            sp, _, ts = history[rng.randrange(len(history) - 1)]
        assert it.handle(odom(boundary.pos_enu_to_ned(sp), (0.0, 0.0, 0.0), t_us=round(ts * 1e6))) is None
        spoofs[kind] += 1
        rejected = sum(it.load_rejected.values())
        assert rejected == rejected_before + 1
        rejected_before = rejected
        assert it.cable.swing_deg < math.degrees(0.2) + 0.5  # the genuine swing, never the spoof's
    assert all(n > 0 for n in spoofs.values())
    assert it.counts["load"] == 300
    assert it.load_rejected["too_far"] + it.load_rejected["jump"] >= spoofs["far"] + spoofs["swung"]
    assert it.load_rejected["clock_jump"] >= 1 and it.load_rejected["stale_time"] >= 1
    # the genuine source goes silent: the spoofer keeps sending, staleness still grows
    t_end = clk.t
    for j in range(50):
        clk.t = t_end + 0.01 * (j + 1)
        pos, _ = _pendulum_load(3.0 + 0.01 * j, length)
        it.handle(
            odom(
                boundary.pos_enu_to_ned((pos[0] + 1.5, 0.0, pos[2])),
                (0.0, 0.0, 0.0),
                t_us=round((3.0 + 0.01 * j) * 1e6),
            )
        )
    assert it.staleness_s()["load"] == pytest.approx(0.5)


def test_load_from_another_system_or_compid_is_not_the_load():
    it = StateIntake(load_compid=197, clock=Clock(), load_checks=LoadChecks(cable_length_m=1.0))
    it.handle(att((1.0, 0.0, 0.0, 0.0)))
    it.handle(lpos((0.0, 0.0, -1.0), (0.0, 0.0, 0.0)))
    other_sys = wire(
        mavlink.MAVLink_odometry_message(
            1000, 1, 1, 0.0, 0.0, -0.1, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.0] * 21, [0.0] * 21, 0, 6, 100
        ),
        sysid=7,
        compid=197,
    )
    assert it.handle(other_sys) is None and not it.has_load
    assert it.handle(odom((0.0, 0.0, -0.1), (0.0, 0.0, 0.0), t_us=1000, compid=198)) is None
    assert it.other_odometry_compids == {198}
    # the first plausible sample from the configured source is the load
    assert it.handle(odom((0.0, 0.0, -0.1), (0.0, 0.0, 0.0), t_us=1000)) == "load"


def test_signed_load_required_refuses_unverified_samples():
    it = StateIntake(load_compid=197, clock=Clock(), load_checks=LoadChecks(require_signed=True))
    msg = odom((0.0, 0.0, -0.1), (0.0, 0.0, 0.0), t_us=1000)
    assert it.handle(msg) is None and it.load_rejected["unsigned"] == 1
    from companion.link.signing import mark_verified

    mark_verified(msg)
    assert it.handle(msg) == "load"


def test_acquisition_needs_consistent_samples_when_asked():
    it = StateIntake(load_compid=197, clock=Clock(), load_checks=LoadChecks(acquire_samples=3))
    it.handle(att((1.0, 0.0, 0.0, 0.0)))
    it.handle(lpos((0.0, 0.0, -1.0), (0.0, 0.0, 0.0)))
    # alternating genuine / spoofed samples never agree three times in a row
    for k in range(10):
        z = -0.1 if k % 2 == 0 else -2.0
        assert it.handle(odom((0.0, 0.0, z), (0.0, 0.0, 0.0), t_us=1000 * (k + 1))) is None
    assert not it.has_load
    for k in range(10, 13):
        got = it.handle(odom((0.0, 0.0, -0.1), (0.0, 0.0, 0.0), t_us=1000 * (k + 1)))
    assert got == "load" and it.has_load
