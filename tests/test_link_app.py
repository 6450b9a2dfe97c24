"""Issue 12, the app side of the link: signing end to end (mission, CLI, fly ↔ sitl-sim with
matching, missing and wrong keys, replayed packets), telemetry rates that are verified,
parameter reads with backoff, run directories that keep the earlier run, and the summary's
`link` section. Flights run on the bundled stand-in in lockstep (the simulator's clock)."""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import json
import os
import socket
from pathlib import Path
from typing import Any

import pytest
from _linkpeers import until
from helpers import REPO, SIM1
from pymavlink import mavutil

from companion import cli
from companion.app import link_setup, run
from companion.app.run_dir import keep_earlier_run
from companion.link.backend import COMPANION_SYSID, MAV_RESULT_ACCEPTED, RESULT_TIMEOUT
from companion.mission.load import MissionError, apply_overrides, load_mission, mission_from_text
from companion.mission.schema import LinkSigning
from sitl_sim import cli as sitl_cli
from sitl_sim.server import SitlServer
from sitl_sim.shell.telemetry_schedule import TelemetrySchedule

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _key_file(path: Path, data: bytes = KEY) -> str:
    path.write_bytes(data)
    os.chmod(path, 0o600)
    return str(path)


def _signed(mission: Any, key_file: str | None, require: bool = True) -> Any:
    sign = None if key_file is None else LinkSigning(key_file, require)
    return dataclasses.replace(mission, link=dataclasses.replace(mission.link, signing=sign))


def _sim_config(mission: Any, key: bytes | None) -> Any:
    cfg = run.bundled_sim_config(mission, rate_hz=mission.sim.control_rate_hz, lockstep=True)
    return dataclasses.replace(cfg, signing_key=key)


# --- the mission and the command lines -------------------------------------------------------


def test_mission_link_signing_parsed_and_relative_to_the_mission(tmp_path) -> None:
    base = SIM1.read_text().replace("vehicle: ../vehicles/", f"vehicle: {REPO / 'config' / 'vehicles'}/")
    assert "\nlink:\n  backend: pymavlink\n" in base

    def with_signing(sub: str) -> str:
        old = "\nlink:\n  backend: pymavlink\n"
        return base.replace(old, f"{old}  signing: {sub}\n")

    m = mission_from_text(with_signing("{key_file: keys/v1.key}"), "m.yaml", tmp_path)
    assert m.link.signing == LinkSigning(str(tmp_path / "keys" / "v1.key"), True)
    m = mission_from_text(with_signing("{key_file: /k, require: false}"), "m.yaml", tmp_path)
    assert m.link.signing == LinkSigning("/k", False)
    assert load_mission(SIM1).link.signing is None
    with pytest.raises(MissionError) as e:
        mission_from_text(with_signing("{require: true}"), "m.yaml", tmp_path)
    assert "link.signing.key_file" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(MissionError, match=r"link\.signing\.key"):
        mission_from_text(with_signing("{key: x}"), "m.yaml", tmp_path)
    # --signing-key gives the key; require stays the mission's, true by default
    over = apply_overrides(load_mission(SIM1), signing_key="/tmp/x.key")
    assert over.link.signing == LinkSigning("/tmp/x.key", True)


def test_fly_and_sitl_sim_refuse_a_bad_key_in_one_line(tmp_path, capsys) -> None:
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 10)
    os.chmod(short, 0o600)
    code = cli.main(["fly", str(SIM1), "--signing-key", str(short), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "--signing-key" in err and "32 bytes" in err
    assert not (tmp_path / "r").exists()  # refused before any log was opened
    key = _key_file(tmp_path / "good.key")
    code = cli.main(["fly", str(SIM1), "--signing-key", key, "--backend", "mavsdk"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "no MAVLink 2 signing" in err
    assert sitl_cli.main(["--signing-key", str(tmp_path / "missing.key"), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "missing.key" in err and "Traceback" not in err
    args = sitl_cli.build_parser().parse_args(["--signing-key", key])
    assert sitl_cli.config_from_args(args).signing_key == KEY


# --- fly ↔ sitl-sim with signing ----------------------------------------------------------------


def test_signed_flight_completes_then_replays_and_a_failed_start_lose_nothing(tmp_path, run_async) -> None:
    """Matching keys: the flight completes and nothing is refused either way. Replaying the
    companion's own signed frames (from its flight.tlog) to the simulator afterwards: all
    refused as replays, the replayed ARM does not arm. Then a failed start in the same run
    directory: the earlier flight's logs are kept aside, byte for byte."""
    key_file = _key_file(tmp_path / "v.key")
    mission = _signed(load_mission(SIM1), key_file)
    out = tmp_path / "run"

    async def go() -> tuple[Any, dict[str, int], bool, int]:
        async with SitlServer(_sim_config(mission, KEY)) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=out)
            refused_in_flight = dict(sim.signing_rejected)
            frames = []
            log = mavutil.mavlink_connection(str(out / "flight.tlog"))
            while (m := log.recv_match()) is not None:
                if m.get_srcSystem() == COMPANION_SYSID:
                    frames.append(bytes(m.get_msgbuf()))
            log.close()
            mode, taken = sim.flight_mode, sim.setpoints_received
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(("127.0.0.1", 0))
                for f in frames:
                    sock.sendto(f, ("127.0.0.1", port))
                ok = await until(lambda: sim.signing_rejected["replay"] >= len(frames), 10.0)
            finally:
                sock.close()
            assert ok, (sim.signing_rejected, len(frames))
            # the replayed OFFBOARD command and setpoints changed nothing
            unchanged = sim.flight_mode == mode and sim.setpoints_received == taken
            return res, refused_in_flight, unchanged, len(frames)

    res, refused, unchanged_by_replay, n = run_async(go(), timeout_s=120)
    assert res.completed, res.reason
    assert refused == {"unsigned": 0, "bad_signature": 0, "replay": 0}
    assert n > 1000 and unchanged_by_replay
    link = json.loads((out / "summary.json").read_text())["link"]
    assert link["signing"] == {"enabled": True, "required": True}
    assert link["rejected"]["bad_signature"] == 0 and link["rejected"]["unsigned"] == 0
    assert link["setpoints_sent"] == res.stats["setpoints_sent"] > 1000
    assert link["messages_received"] > link["setpoints_sent"]
    assert 99.0 < link["rate_achieved_hz"] < 101.0
    streams = link["telemetry"]["streams"]
    assert set(streams) == {"ATTITUDE_QUATERNION@1", "LOCAL_POSITION_NED@1", "ODOMETRY@1", "ODOMETRY@197"}
    assert all(s["holds"] and s["ack"] == "ACCEPTED" for s in streams.values())
    assert link["telemetry"]["params"]["MC_ROLL_P"]["value"] > 0

    # the failed start after the good flight (the serial device that does not exist)
    tlog_hash = hashlib.sha256((out / "flight.tlog").read_bytes()).hexdigest()
    code = cli.main(["fly", str(SIM1), "--connect", "serial:///dev/ttyNOPE0:921600", "--out", str(out)])
    assert code == 1
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run-")]
    assert len(kept) == 1
    assert hashlib.sha256((kept[0] / "flight.tlog").read_bytes()).hexdigest() == tlog_hash
    assert json.loads((kept[0] / "summary.json").read_text())["completed"] is True
    failed = json.loads((out / "summary.json").read_text())
    assert failed["completed"] is False and failed["earlier_run_moved_to"] == str(kept[0])


def test_companion_without_the_key_is_refused_and_told(tmp_path, run_async) -> None:
    """The simulator signs and requires signatures; a companion without a key sees signed
    frames, stops with one line naming --signing-key, and the simulator refused its frames."""
    mission = load_mission(SIM1)

    async def go() -> tuple[Any, dict[str, int]]:
        async with SitlServer(_sim_config(mission, KEY)) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=tmp_path)
            return res, dict(sim.signing_rejected)

    res, refused = run_async(go(), timeout_s=60)
    assert not res.completed and res.exit_code == 2
    assert "--signing-key" in res.reason and "\n" not in res.reason
    assert refused["unsigned"] > 0 and refused["bad_signature"] == 0
    assert res.summary["link"]["setpoints_sent"] == 0


def test_wrong_key_nothing_is_believed_either_way(tmp_path, run_async) -> None:
    """Different keys: the companion drops every frame of the vehicle as badly signed (no
    heartbeat, one line that says so), the simulator drops every frame of the companion."""
    mission = _signed(load_mission(SIM1), _key_file(tmp_path / "other.key", OTHER))

    async def go() -> tuple[Any, dict[str, int], bool]:
        async with SitlServer(_sim_config(mission, KEY)) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=tmp_path)
            return res, dict(sim.signing_rejected), sim.armed

    res, refused, armed = run_async(go(), timeout_s=60)
    assert not res.completed and not armed
    assert "no heartbeat" in res.reason and "bad signature" in res.reason
    link = res.summary["link"]
    assert link["rejected"]["bad_signature"] > 0 and link["messages_received"] == 0
    assert refused["bad_signature"] > 0 and refused["unsigned"] == 0


def test_sitl_sim_with_a_key_accepts_radio_status_unsigned_and_nothing_else(run_async) -> None:
    """As PX4 with a key: an unsigned RADIO_STATUS is taken, an unsigned PARAM_REQUEST_READ
    and an unsigned ARM are refused (counted, no answer)."""
    from pymavlink.dialects.v20 import common as mavlink

    mission = load_mission(SIM1)
    cfg = dataclasses.replace(_sim_config(mission, KEY), lockstep=False)

    async def go() -> tuple[dict[str, int], int, bool]:
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(("127.0.0.1", 0))
                n0 = sim.rx_messages
                radio = mav.radio_status_encode(200, 190, 50, 40, 30, 0, 0)
                sock.sendto(radio.pack(mav), ("127.0.0.1", port))
                taken = await until(lambda: sim.rx_messages > n0, 5.0)
                sock.sendto(
                    mav.param_request_read_encode(1, 1, b"MC_ROLL_P", -1).pack(mav), ("127.0.0.1", port)
                )
                sock.sendto(
                    mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", port)
                )
                ok = await until(lambda: sim.signing_rejected["unsigned"] >= 2, 5.0)
                assert taken and ok
                return dict(sim.signing_rejected), sim.rx_messages - n0, sim.armed
            finally:
                sock.close()

    refused, handled, armed = run_async(go(), timeout_s=30)
    assert refused == {"unsigned": 2, "bad_signature": 0, "replay": 0}
    assert handled == 1 and not armed


# --- telemetry rates and parameter reads over a bad link (pure asyncio, no sockets) ----------


class _Msg:
    def __init__(self, comp: int, msg_id: int, t_s: float) -> None:
        self._comp, self._id, self.time_usec = comp, msg_id, int(t_s * 1e6)

    def get_srcSystem(self) -> int:
        return 1

    def get_srcComponent(self) -> int:
        return self._comp

    def get_type(self) -> str:
        return {link_setup.ODOMETRY: "ODOMETRY"}[self._id]


class _StubbornVehicle:
    """ODOMETRY stays at 30 Hz until the Nth request; ACKs lost as configured; the vehicle's
    clock is advanced by the test's `wait_samples` (no wall-clock sleeps)."""

    def __init__(self, applies_on: int | None, acks_lost: int = 0) -> None:
        self.applies_on, self.acks_lost = applies_on, acks_lost
        self.requests = 0
        self.rate_hz = 30.0
        self.t_s = 0.0
        self.param_timeouts: list[float] = []
        self.param_fail = 0

    async def set_message_interval(
        self, compid: int, msg_id: int, interval_us: float, timeout_s: float
    ) -> int:
        self.requests += 1
        if self.applies_on is not None and self.requests >= self.applies_on:
            self.rate_hz = 1e6 / interval_us
        if self.requests <= self.acks_lost:
            return RESULT_TIMEOUT
        return MAV_RESULT_ACCEPTED

    async def read_param(self, name: str, timeout_s: float) -> float | None:
        self.param_timeouts.append(timeout_s)
        if len(self.param_timeouts) <= self.param_fail:
            return None
        return 12.0


def _feed_at(vehicle: _StubbornVehicle, meter: link_setup.RateMeter, loss: float = 0.0):
    import random

    rng = random.Random(7)

    async def wait_samples(_t: float) -> None:
        for _ in range(10):  # 10 samples of the vehicle's clock per call
            vehicle.t_s += 1.0 / vehicle.rate_hz
            if rng.random() >= loss:
                meter.feed(_Msg(1, link_setup.ODOMETRY, vehicle.t_s))
        await asyncio.sleep(0)

    return wait_samples


def test_a_rate_request_is_repeated_until_the_stream_holds(run_async) -> None:
    v = _StubbornVehicle(applies_on=3, acks_lost=1)
    meter = link_setup.RateMeter(1)
    s = link_setup.StreamCheck(1, link_setup.ODOMETRY, 100.0)
    wait = _feed_at(v, meter, loss=0.2)
    run_async(link_setup.verify_telemetry_rates(v, meter, [s], wait_samples=wait), timeout_s=10)
    assert s.holds and s.tries == 3 and s.ack == "ACCEPTED"
    assert 70.0 < s.observed_hz < 90.0  # 100 Hz asked, 20 % lost on the way
    assert link_setup.failed_streams([s]) == "" and not meter.active


def test_a_rate_that_never_holds_is_one_line_naming_the_stream(run_async) -> None:
    v = _StubbornVehicle(applies_on=None)
    meter = link_setup.RateMeter(1)
    s = link_setup.StreamCheck(1, link_setup.ODOMETRY, 100.0)
    run_async(link_setup.verify_telemetry_rates(v, meter, [s], wait_samples=_feed_at(v, meter)), timeout_s=10)
    line = link_setup.failed_streams([s])
    assert not s.holds and s.tries == 5 and v.requests == 5
    assert "ODOMETRY@1 at 30 Hz of the 100 Hz asked after 5 requests" in line and "\n" not in line


def test_param_reads_back_off_and_say_what_they_got(run_async) -> None:
    v = _StubbornVehicle(applies_on=None)
    v.param_fail = 3
    rep = link_setup.LinkSetupReport()
    got = run_async(link_setup.read_param_with_backoff(v, "MC_ROLL_P", rep, first_timeout_s=0.1), timeout_s=5)
    assert got == 12.0 and rep.params["MC_ROLL_P"].tries == 4
    assert v.param_timeouts == pytest.approx([0.1, 0.2, 0.4, 0.8])
    v2 = _StubbornVehicle(applies_on=None)
    v2.param_fail = 99
    rep2 = link_setup.LinkSetupReport()
    read = link_setup.read_param_with_backoff(v2, "MC_YAW_P", rep2, first_timeout_s=0.01)
    assert run_async(read, timeout_s=5) is None
    assert rep2.as_dict()["params"]["MC_YAW_P"] == {"value": None, "tries": 5}


def test_fly_refuses_to_start_when_the_simulator_ignores_rate_requests(
    tmp_path, run_async, monkeypatch
) -> None:
    """The issue's case: ODOMETRY stays at its 30 Hz default. fly says so in one line and does
    not arm; the summary records what was asked and seen."""
    mission = load_mission(SIM1)
    monkeypatch.setattr(TelemetrySchedule, "set_interval", lambda self, *a, **k: True)  # ACK, change nothing
    cfg = dataclasses.replace(_sim_config(mission, None), lockstep=False)

    async def go() -> tuple[Any, bool]:
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=tmp_path)
            return res, sim.armed

    res, armed = run_async(go(), timeout_s=90)
    assert not res.completed and not armed and res.exit_code == 1
    assert res.reason.startswith("telemetry rate not reached: ") and "ODOMETRY@1 at 30 Hz" in res.reason
    streams = res.summary["link"]["telemetry"]["streams"]
    assert streams["ODOMETRY@1"]["tries"] == 5 and not streams["ODOMETRY@1"]["holds"]
    assert res.summary["link"]["setpoints_sent"] == 0


# --- run directories --------------------------------------------------------------------------


def test_keep_earlier_run_moves_only_run_files_and_never_overwrites(tmp_path) -> None:
    out = tmp_path / "fly-x"
    assert keep_earlier_run(out) is None and out.is_dir()
    (out / "notes.txt").write_text("mine")
    assert keep_earlier_run(out) is None  # no run there: nothing moved
    seen = []
    for k in range(3):
        (out / "flight.tlog").write_bytes(bytes([k]) * 10)
        (out / "summary.json").write_text(str(k))
        os.utime(out / "flight.tlog", (1_700_000_000, 1_700_000_000))  # the same second each time
        dest = keep_earlier_run(out)
        assert dest is not None and dest.parent == tmp_path
        seen.append(dest)
        assert (dest / "flight.tlog").read_bytes() == bytes([k]) * 10
        assert not (out / "flight.tlog").exists() and (out / "notes.txt").read_text() == "mine"
    assert len(set(seen)) == 3 and seen[1].name == seen[0].name + "-2"


# --- a bad radio: 30 % loss + 20 ms ± 5 ms, real time ------------------------------------------


@pytest.mark.slow
def test_thirty_percent_loss_ends_commanded_and_loses_nothing(tmp_path, run_async) -> None:
    """Whatever the flight does on this link (it may abort or trip a failsafe), it ends with
    the vehicle in Hold or Land or disarmed, the run's logs are all there and readable, and the
    summary's link section shows the loss (setpoints the vehicle took < those sent) and the
    rate the control loop got. Seeded; real time (lockstep does not model lost setpoints)."""
    from companion.logs.runlog import read_csv
    from sitl_sim.plant.faults import FaultConfig

    mission = load_mission(SIM1)
    cfg = dataclasses.replace(
        _sim_config(mission, None),
        lockstep=False,
        load_rate_hz=50.0,
        faults=FaultConfig(loss_pct=30.0, latency_ms=20.0, jitter_ms=5.0),
    )

    async def go() -> tuple[Any, str, bool, int]:
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=tmp_path)
            return res, sim.flight_mode, sim.armed, sim.setpoints_received

    res, mode, armed, taken = run_async(go(), timeout_s=150)
    assert mode in ("HOLD", "LAND") or not armed, (mode, armed, res.reason)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == res.exit_code and summary["reason"] == res.reason
    rows = read_csv(tmp_path / "run.csv")["t_s"]
    # the mission started (OFFBOARD and arming got through the loss) and every step has its row
    steps = (summary.get("fly") or {}).get("steps", 0)
    assert steps > 0, res.reason
    assert len(rows) == steps, res.reason
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    n = 0
    while log.recv_match() is not None:
        n += 1
    log.close()
    link = summary["link"]
    assert n == link["messages_sent"] + link["messages_received"]  # every frame in and out
    assert link["setpoints_received"] is None  # not known from an external simulator's link
    assert 0.5 * link["setpoints_sent"] < taken < 0.85 * link["setpoints_sent"]
    assert 40.0 < link["rate_achieved_hz"] < 90.0
    assert all(s["holds"] for s in link["telemetry"]["streams"].values())
