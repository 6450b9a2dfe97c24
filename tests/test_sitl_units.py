"""Pure parts of the simulator shell: scenario YAML, fault parsing and schedule, the PX4 commander
rules, the position controller, the CLI's argument handling."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from sitl_sim.cli import build_parser, config_from_args
from sitl_sim.plant.faults import FaultConfig, FaultInjector, Gust, parse_blackout, parse_gust, parse_motor
from sitl_sim.plant.scenario import ScenarioError, default_scenario, load_scenario
from sitl_sim.px4.commander import (
    ACCEPTED,
    DENIED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Commander,
    Mode,
    PositionController,
    commander_param_specs,
    mode_from_custom,
    mode_from_px4,
)


# --------------------------------------------------------------------------- scenario
def test_default_scenario_is_table1_start() -> None:
    sc = default_scenario(0.3)
    assert sc.load_pos_enu_m == (0.0, 0.0, 0.0)
    assert sc.uav_pos_enu_m == (0.15, 0.0, 0.0)
    assert sc.uav_quat_wxyz == (1.0, 0.0, 0.0, 0.0)


def test_scenario_yaml_ok(tmp_path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("uav_pos_enu_m: [0, 0, 0.3]\nuav_yaw_rad: 1.0\nhome: {lat_deg: 10, lon_deg: 20, alt_m: 5}\n")
    sc = load_scenario(p, 0.3)
    assert sc.uav_pos_enu_m == (0.0, 0.0, 0.3) and sc.load_pos_enu_m == (0.0, 0.0, 0.0)
    assert (sc.home_lat_deg, sc.home_lon_deg, sc.home_alt_m) == (10.0, 20.0, 5.0)
    assert sc.uav_quat_wxyz == pytest.approx((math.cos(0.5), 0, 0, math.sin(0.5)))


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("uav_pos_enu_m: [0, 0]\n", ":1: uav_pos_enu_m: expected a list of 3"),
        ("name: x\nbogus: 1\n", ":2: bogus: unknown key"),
        ("uav_pos_enu_m: [1, 0, 0]\n", "more than the cable length"),
        ("load_pos_enu_m: [0, 0, -1]\nuav_pos_enu_m: [0, 0, 0]\n", "below the ground"),
        ("home: {lat_deg: 100}\n", "home.lat_deg"),
        ("uav_yaw_rad: .nan\n", "uav_yaw_rad: expected a finite number"),
        ("uav_pos_enu_m: [0, 0\n", "invalid YAML"),
    ],
)
def test_scenario_yaml_errors_are_one_line(tmp_path, text: str, fragment: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p, 0.3)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(p)) and fragment in msg


# --------------------------------------------------------------------------- faults
def test_fault_flag_parsing() -> None:
    assert parse_blackout("5:6.5") == (5.0, 6.5)
    g = parse_gust("1:2:3,0,-1")
    assert g == Gust(1.0, 2.0, (3.0, 0.0, -1.0))
    m = parse_motor("2:0.6@4")
    assert (m.index, m.efficiency, m.t_s) == (2, 0.6, 4.0)
    for bad, fn in [
        ("6:5", parse_blackout),
        ("x", parse_blackout),
        ("1:0:1,1,1", parse_gust),
        ("1:2:3", parse_gust),
        ("4:0.5", parse_motor),
        ("1:1.5", parse_motor),
        ("1", parse_motor),
    ]:
        with pytest.raises(ValueError) as err:
            fn(bad)
        assert "\n" not in str(err.value)


def test_gust_shape_and_schedule() -> None:
    g = Gust(1.0, 2.0, (4.0, 0.0, 0.0))
    assert g.force_at(0.99) == (0.0, 0.0, 0.0)
    assert g.force_at(2.0)[0] == pytest.approx(4.0)  # peak at the middle
    assert g.force_at(1.5)[0] == pytest.approx(2.0)
    assert g.force_at(3.0) == (0.0, 0.0, 0.0)
    inj = FaultInjector(FaultConfig(gusts=(g,)))
    inj.add_gust(1.5, 1.0, (0.0, 2.0, 0.0))
    assert inj.gust_force_enu_n(2.0) == pytest.approx((4.0, 2.0, 0.0))


def test_link_loss_and_blackout_statistics() -> None:
    import numpy as np

    inj = FaultInjector(FaultConfig(loss_pct=25.0, blackout_s=(2.0, 3.0)))
    rng = np.random.default_rng(0)
    lost = sum(inj.drop(0.5, rng, incoming=True) for _ in range(20000))
    assert 0.24 < lost / 20000 < 0.26
    assert all(inj.drop(2.5, rng, incoming=False) for _ in range(100))
    assert not inj.in_blackout(3.0)
    with pytest.raises(ValueError):
        FaultConfig(loss_pct=120)


def test_vehicle_faults_fire_once_on_time() -> None:
    calls = []

    class P:
        def cut_cable(self):
            calls.append("cut")

        def set_motor_efficiency(self, i, eta):
            calls.append((i, eta))

    inj = FaultInjector(FaultConfig(cable_snap_t_s=2.0))
    inj.set_motor_efficiency(1, 0.5, at_t_s=1.0)
    assert inj.apply_vehicle_faults(0.5, P()) == [] and calls == []
    assert inj.apply_vehicle_faults(1.0, P()) == ["Fault: motor 2 efficiency 0.50"]
    assert inj.apply_vehicle_faults(2.0, P()) == ["Fault: cable snapped"]
    assert inj.apply_vehicle_faults(3.0, P()) == []
    assert calls == [(1, 0.5), "cut"]


# --------------------------------------------------------------------------- commander
def _cmd() -> Commander:
    return Commander({k: float(s.default) for k, s in commander_param_specs(0.4).items()})


def test_mode_encoding_roundtrip() -> None:
    for m in Mode:
        assert mode_from_custom(m.custom_mode) is m
    assert Mode.HOLD.custom_mode == 0x03040000
    assert mode_from_px4(6, 0) is Mode.OFFBOARD and mode_from_px4(9, 0) is None


def test_offboard_stream_rule() -> None:
    c = _cmd()
    # disarmed: OFFBOARD without setpoints accepted; arming in it refused
    assert c.request_mode(0.0, Mode.OFFBOARD).acks == [ACCEPTED]
    d = c.request_arm(0.1, True, False, landed=True, battery_ok=True)
    assert d.acks == [TEMPORARILY_REJECTED] and not c.armed
    for i in range(10):  # 0.9 s of a 10 Hz stream: not yet
        c.on_setpoint(1.0 + 0.1 * i)
    assert c.request_arm(1.9, True, False, landed=True, battery_ok=True).acks == [TEMPORARILY_REJECTED]
    c.on_setpoint(2.0)
    assert c.request_arm(2.0, True, False, landed=True, battery_ok=True).acks == [ACCEPTED] and c.armed
    # a gap > 0.5 s restarts the stream
    c2 = _cmd()
    assert c2.request_arm(0.0, True, False, landed=True, battery_ok=True).acks == [ACCEPTED]  # Hold
    c2.on_setpoint(0.0)
    c2.on_setpoint(0.6)
    c2.on_setpoint(1.2)
    assert c2.request_mode(1.2, Mode.OFFBOARD).acks == [ACCEPTED, TEMPORARILY_REJECTED]
    assert c2.mode is Mode.HOLD
    assert c2.request_mode(1.2, None).acks == [UNSUPPORTED]


def test_disarm_in_air_denied_unless_forced() -> None:
    c = _cmd()
    c.request_arm(0.0, True, False, landed=True, battery_ok=True)
    assert c.request_arm(1.0, False, False, landed=False, battery_ok=True).acks == [DENIED] and c.armed
    assert c.request_arm(1.0, False, True, landed=False, battery_ok=True).acks == [ACCEPTED] and not c.armed


def _offboard_then_silent(c: Commander) -> None:
    """Armed in OFFBOARD, the last setpoint at 1.1 s."""
    for i in range(12):
        c.on_setpoint(0.1 * i)
    c.request_mode(1.1, Mode.OFFBOARD)
    c.request_arm(1.1, True, False, landed=True, battery_ok=True)


def test_failsafe_as_px4_position_without_sticks_descends_and_regain() -> None:
    # the real PX4 SITL (COM_OBL_RC_ACT 0, its default): POSCTL 1.0-1.2 s after the last
    # setpoint, descending at once with no manual control, disarmed 8.3 s after touchdown (its
    # land detector, then COM_DISARM_LAND), and back in OFFBOARD within 0.5 s when the setpoints
    # return (docs/px4_fidelity.md)
    c = _cmd()
    assert c.params["COM_OBL_RC_ACT"] == 0
    _offboard_then_silent(c)
    # last setpoint at 1.1: loss at 2.1 exactly, not before
    assert c.update(2.09, landed=False, in_air=True, battery_ok=True).texts == []
    assert not c.descending
    d = c.update(2.1, landed=False, in_air=True, battery_ok=True)
    assert c.mode is Mode.POSCTL and c.descending and d.heartbeat
    assert any("Failsafe activated" in t for _, t in d.texts)
    assert any("descending" in t for _, t in d.texts)
    # no hold phase: nothing else happens while it descends; landed, it disarms after
    # SIM_LAND_DET_T + COM_DISARM_LAND (6.4 + 2 s: PX4 8.34 s), not before
    c.update(9.0, landed=False, in_air=True, battery_ok=True)
    assert c.mode is Mode.POSCTL and c.descending
    c.update(10.0, landed=True, in_air=False, battery_ok=True)
    c.update(18.39, landed=True, in_air=False, battery_ok=True)
    assert c.armed and c.descending
    d = c.update(18.4, landed=True, in_air=False, battery_ok=True)
    assert not c.armed and not c.descending and any("Disarmed by landing" in t for _, t in d.texts)
    # a mode command ends the failsafe descent (the companion's Hold)
    c = _cmd()
    _offboard_then_silent(c)
    c.update(2.1, landed=False, in_air=True, battery_ok=True)
    c.request_mode(2.2, Mode.HOLD)
    assert c.mode is Mode.HOLD and not c.descending
    # the stream returning gives OFFBOARD back
    c = _cmd()
    _offboard_then_silent(c)
    c.update(2.1, landed=False, in_air=True, battery_ok=True)
    assert c.descending
    c.on_setpoint(2.6)
    d = c.update(2.61, landed=False, in_air=True, battery_ok=True)
    assert c.mode is Mode.OFFBOARD and not c.descending and c.failsafe_t is None
    assert any("regained" in t for _, t in d.texts)


@pytest.mark.parametrize(("action", "mode"), [(4, Mode.LAND), (3, Mode.LAND), (5, Mode.HOLD)])
def test_failsafe_other_actions_at_once(action: int, mode: Mode) -> None:
    c = _cmd()
    c.params["COM_OBL_RC_ACT"] = action
    _offboard_then_silent(c)
    c.update(2.1, landed=False, in_air=True, battery_ok=True)
    assert c.mode is mode and not c.descending
    if mode is Mode.LAND:  # landed: disarm after the land detector and COM_DISARM_LAND
        c.update(6.0, landed=True, in_air=False, battery_ok=True)
        c.update(14.39, landed=True, in_air=False, battery_ok=True)
        assert c.armed
        c.update(14.4, landed=True, in_air=False, battery_ok=True)
        assert not c.armed


def test_failsafe_terminate_disarms() -> None:
    c = _cmd()
    c.params["COM_OBL_RC_ACT"] = 6
    _offboard_then_silent(c)
    d = c.update(2.1, landed=False, in_air=True, battery_ok=True)
    assert not c.armed and any("Disarmed by failsafe" in t for _, t in d.texts)


def test_preflight_auto_disarm() -> None:
    c = _cmd()
    c.request_arm(0.0, True, False, landed=True, battery_ok=True)
    c.update(9.9, landed=True, in_air=False, battery_ok=True)
    assert c.armed
    c.update(10.0, landed=True, in_air=False, battery_ok=True)
    assert not c.armed


def test_position_controller_converges_on_a_point_mass() -> None:
    """The PX4-like cascade flies a point mass (thrust along the commanded body z) to the target."""
    params = {k: float(s.default) for k, s in commander_param_specs(0.4).items()}
    pc = PositionController(9.81, params)
    g, m_per_norm = 9.81, 9.81 / 0.4  # acceleration per unit normalised thrust
    p, v = [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]
    dt = 0.004
    for _ in range(int(15 / dt)):
        q, thr = pc.update(tuple(p), tuple(v), (2.0, -1.0, 3.0), (0, 0, 0), (0, 0, 0), 0.3, dt)
        w, x, y, z = q
        bz = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
        a = [thr * m_per_norm * bz[0], thr * m_per_norm * bz[1], thr * m_per_norm * bz[2] - g]
        for i in range(3):
            v[i] += a[i] * dt
            p[i] += v[i] * dt
    assert p == pytest.approx([2.0, -1.0, 3.0], abs=0.02)
    assert math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)) == pytest.approx(
        0.3, abs=1e-6
    )


# --------------------------------------------------------------------------- CLI
def test_cli_flags_build_the_config(tmp_path) -> None:
    args = build_parser().parse_args(
        [
            "--connect",
            "udpin://127.0.0.1:0",
            "--lockstep",
            "--lockstep-rate",
            "250",
            "--seed",
            "7",
            "--loss",
            "5",
            "--blackout",
            "3:4",
            "--gust",
            "1:1:2,0,0",
            "--cable-snap",
            "9",
            "--motor-efficiency",
            "0:0.7@2",
            "--param",
            "COM_OF_LOSS_T=0.5",
            "--load-compid",
            "42",
            "--home",
            "1,2,3",
        ]
    )
    cfg = config_from_args(args)
    assert cfg.lockstep and cfg.lockstep_rate_hz == 250 and cfg.seed == 7 and cfg.load_compid == 42
    assert cfg.faults.loss_pct == 5 and cfg.faults.blackout_s == (3.0, 4.0) and cfg.faults.cable_snap_t_s == 9
    assert cfg.faults.motor_faults[0].efficiency == 0.7 and cfg.params == {"COM_OF_LOSS_T": 0.5}
    assert cfg.scenario.home_alt_m == 3.0


@pytest.mark.parametrize(
    "argv",
    [
        ["--connect", "udp://x:1"],
        ["--speed", "0"],
        ["--speed", "2", "--lockstep"],
        ["--loss", "abc"],
        ["--vehicle", "/nonexistent.yaml"],
        ["--param", "NOPE=1"],
        ["--lockstep", "--lockstep-rate", "300"],
    ],
)
def test_cli_bad_input_is_one_line(argv) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "sitl_sim.cli", *argv], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and r.stderr.startswith("sitl-sim: ")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_clean_shutdown_on_signal(sig) -> None:
    p = subprocess.Popen(
        [sys.executable, "-m", "sitl_sim.cli", "--connect", "udpin://127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        line = p.stdout.readline()  # the start-up line: the loop is running
        assert "sitl-sim:" in line and "bound 127.0.0.1:" in line
        t0 = time.monotonic()
        p.send_signal(sig)
        out, err = p.communicate(timeout=20)
        assert p.returncode == 0, err
        assert "stopped at t=" in out and "Traceback" not in err
        assert time.monotonic() - t0 < 20
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


# --------------------------------------------------------------------------- fast encoder
@pytest.mark.parametrize(
    "name",
    [
        "system_time",
        "attitude_quaternion",
        "attitude",
        "local_position_ned",
        "global_position_int",
        "highres_imu",
        "odometry",
    ],
)
def test_fast_packer_gives_pymavlink_bytes(name: str) -> None:
    """The simulator's telemetry encoder must be byte-identical to pymavlink's (same sequence
    numbers, trailing-zero trimming, CRC), including zero and NaN fields."""
    import random

    from pymavlink.dialects.v20 import common as mavlink

    from sitl_sim.wire.fastpack import FastPack

    cls = getattr(mavlink, f"MAVLink_{name}_message")
    rng = random.Random(7)
    ref_out: list[bytes] = []
    fast_out: list[bytes] = []
    ref = mavlink.MAVLink(type("W", (), {"write": lambda _s, b: ref_out.append(bytes(b))})(), 1, 197)
    fast = mavlink.MAVLink(type("W", (), {"write": lambda _s, b: fast_out.append(bytes(b))})(), 1, 197)
    ref.seq = fast.seq = 250  # wraps within the run
    fp = FastPack(fast, cls)
    fmt = {n: t for n, t in zip(cls.fieldnames, cls.fieldtypes)}
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))

    def value(typ: str, case: int) -> float | int:
        if typ in ("float", "double"):
            return [0.0, float("nan"), rng.uniform(-1e3, 1e3)][case % 3]
        bits = int("".join(ch for ch in typ if ch.isdigit()))
        if case % 3 == 0:
            return 0
        lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if not typ.startswith("u") else (0, 2**bits - 1)
        return rng.randint(lo, hi)

    for case in range(12):
        args = []
        for n in cls.fieldnames:
            typ = fmt[n]
            if lengths[n]:
                args.append([value(typ, case + j) for j in range(lengths[n])])
            else:
                args.append(value(typ, case))
        ref.send(cls(*args))
        fp.send(*args)
    assert len(fast_out) == len(ref_out) == 12
    for a, b in zip(fast_out, ref_out):
        assert a == b
    assert fast.seq == ref.seq
    parser = mavlink.MAVLink(None)
    for a in fast_out:
        msg = parser.parse_char(a)
        assert msg is not None and msg.get_type() == cls.msgname


def test_auto_disarm_after_the_land_detector_and_com_disarm_land() -> None:
    # PX4 on our physics: touchdown -> disarmed 8.34 s (failsafe descent), 8.59 s (Land); the
    # stand-in: SIM_LAND_DET_T 6.4 s of ground contact, then COM_DISARM_LAND 2 s
    c = _cmd()
    assert c.params["SIM_LAND_DET_T"] == pytest.approx(6.4) and c.params["COM_DISARM_LAND"] == 2.0
    c.request_arm(0.0, True, False, landed=True, battery_ok=True)
    c.update(1.0, landed=False, in_air=True, battery_ok=True)  # took off
    c.update(5.0, landed=True, in_air=False, battery_ok=True)  # touchdown
    c.update(8.0, landed=False, in_air=True, battery_ok=True)  # a bounce restarts the detector
    c.update(9.0, landed=True, in_air=False, battery_ok=True)
    c.update(17.39, landed=True, in_air=False, battery_ok=True)
    assert c.armed
    c.update(17.4, landed=True, in_air=False, battery_ok=True)
    assert not c.armed
    # COM_DISARM_LAND < 0: never auto-disarmed
    c = _cmd()
    c.params["COM_DISARM_LAND"] = -1.0
    c.request_arm(0.0, True, False, landed=True, battery_ok=True)
    c.update(1.0, landed=False, in_air=True, battery_ok=True)
    c.update(2.0, landed=True, in_air=False, battery_ok=True)
    c.update(60.0, landed=True, in_air=False, battery_ok=True)
    assert c.armed
