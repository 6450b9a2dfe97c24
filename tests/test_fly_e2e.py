"""End to end: `companion fly` against sitl-sim over UDP, serial (pty) and with both backends.

Lockstep runs are driven by the simulator's clock (no sleeps); real-time ones are bounded by
wall-clock timeouts. Each flight writes the real logs; assertions read them back.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import DELIVERY, REPO, SIM1
from pymavlink import mavutil

from companion.app import options, run
from companion.link.transport import open_fd_transport
from companion.logs.runlog import read_csv
from companion.mission.load import load_mission
from sitl_sim.plant.faults import FaultConfig
from sitl_sim.server import SitlConfig, SitlServer


@pytest.fixture(scope="module")
def simulate_sim1() -> dict:
    from companion.offline.simulate import simulate

    return simulate(load_mission(SIM1), plots=False).summary


def wall_tolerant(mission):
    """The mission with its telemetry/load staleness limits (0.3 s of wall clock in the app) at
    2 s: for flights whose subject is not that timeout, so a test process descheduled on a
    loaded machine (0.44 s seen at load 8) does not trip it. The lockstep simulator's own clock
    carries the flight; the timeout itself is tested by the blackout tests."""
    import dataclasses

    fs = dataclasses.replace(mission.failsafes, telemetry_timeout_s=2.0, load_timeout_s=2.0)
    return dataclasses.replace(mission, failsafes=fs)


def tlog_messages(path: Path) -> list:
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    try:
        while True:
            x = m.recv_match()
            if x is None:
                return out
            out.append(x)
    finally:
        m.close()  # else the open log file is found unclosed later (ResourceWarning)


def check_completed(res, out: Path, simulate_summary: dict) -> None:
    assert res.exit_code == 0, res.reason
    assert res.completed
    summary = json.loads((out / "summary.json").read_text())
    # the same summary as simulate (runlog's keys, and the same phases in the same order)
    core = {
        "completed",
        "reason",
        "controller",
        "mission",
        "seed",
        "phases",
        "setup_time_s",
        "pull_time_s",
        "raise_time_s",
        "lift_time_s",
        "track",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "rows",
        "control_rate_hz",
    }
    assert core <= set(simulate_summary) and core <= set(summary)
    assert set(summary["track"]) == set(simulate_summary["track"])
    assert [p["mode"] for p in summary["phases"]] == [p["mode"] for p in simulate_summary["phases"]]
    err_fly = summary["track"]["load_pos_err_max_m"]
    err_sim = simulate_summary["track"]["load_pos_err_max_m"]
    assert err_fly <= 2.0 * err_sim, (err_fly, err_sim)
    cols = read_csv(out / "run.csv")
    assert len(cols["t_s"]) == summary["rows"] > 100
    msgs = tlog_messages(out / "flight.tlog")
    kinds = {x.get_type() for x in msgs}
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "ODOMETRY", "COMMAND_ACK"} <= kinds


def test_bundled_simulator_udp_pymavlink(tmp_path, run_async, simulate_sim1):
    mission = wall_tolerant(load_mission(SIM1))
    res = run_async(run.run_fly(mission, connect=None, out_dir=tmp_path), timeout_s=90)
    check_completed(res, tmp_path, simulate_sim1)
    assert res.stats["lockstep"] is True
    assert res.summary["backend"] == "pymavlink"
    # one mission step (companion.flight.step) in both: in lockstep on the same plant, fly and
    # simulate differ by the wire's float32 rounding, the simulator's telemetry and the phase of
    # the inner loop's 4 ms rate-loop samples (PX4's, at fixed plant times: simulate's mission starts
    # on one, the bundled flight's a whole number of 10 ms steps after the simulator started, 0 or
    # 2 ms off one). Before the rate loop was sampled (issue 9) they agreed to 1e-6 m / 1e-5 m;
    # with it, measured 0.76 mm / 0.31 mm (0.75 / 0.31 mm with PX4's D term, 18 Dec): the sample
    # phase at the taut event (Pull → Raise) moves the load by that much
    fly_tr, sim_tr = res.summary["track"], simulate_sim1["track"]
    assert abs(fly_tr["load_pos_err_max_m"] - sim_tr["load_pos_err_max_m"]) < 1.5e-3, (fly_tr, sim_tr)
    assert abs(fly_tr["load_pos_err_rms_m"] - sim_tr["load_pos_err_rms_m"]) < 6e-4, (fly_tr, sim_tr)
    starts = [(p["mode"], round(p["start_s"], 2)) for p in res.summary["phases"]]
    assert starts == [(p["mode"], round(p["start_s"], 2)) for p in simulate_sim1["phases"]]


def test_serial_pty_pymavlink(tmp_path, run_async, pty_pair, simulate_sim1):
    master, slave = pty_pair

    async def go():
        cfg = SitlConfig(connect="udpin://127.0.0.1:0", lockstep=True, lockstep_rate_hz=100.0, seed=0)
        transport = await open_fd_transport(master)
        async with SitlServer(cfg, transport=transport) as sim:
            res = await run.run_fly(
                wall_tolerant(load_mission(SIM1)), connect=f"serial://{slave}:921600", out_dir=tmp_path
            )
            return res, sim.lockstep_timeouts

    res, timeouts = run_async(go(), timeout_s=90)
    check_completed(res, tmp_path, simulate_sim1)
    assert timeouts == 0


@pytest.mark.mavsdk
def test_udp_mavsdk_backend_real_time(tmp_path, run_async, simulate_sim1):
    mission = load_mission(SIM1)
    res = run_async(run.run_fly(mission, connect=None, backend="mavsdk", out_dir=tmp_path), timeout_s=120)
    check_completed(res, tmp_path, simulate_sim1)
    assert res.stats["lockstep"] is False
    assert res.summary["backend"] == "mavsdk"


def test_delivery_mission_completes_and_disarms(tmp_path, run_async):
    mission = wall_tolerant(load_mission(DELIVERY))
    res = run_async(run.run_fly(mission, connect=None, out_dir=tmp_path), timeout_s=90)
    assert res.exit_code == 0, res.reason
    modes = [p["mode"] for p in res.summary["phases"]]
    for m in ("Setup", "Raise", "Track", "Lower", "SetDown", "Release", "Land"):
        assert m in modes
    assert any(
        x.get_type() == "COMMAND_LONG" and x.command == 400 and x.param1 == 0
        for x in tlog_messages(tmp_path / "flight.tlog")
    )


def _sim_with(**kw) -> SitlConfig:
    return SitlConfig(connect="udpin://127.0.0.1:0", lockstep=True, lockstep_rate_hz=100.0, seed=0, **kw)


def test_blackout_mid_track_trips_within_timeout_logs_intact(tmp_path, run_async):
    mission = load_mission(SIM1)
    seen: dict = {}

    async def go():
        # Track runs from about 7 s to 13 s of sim time: black out 9.0 .. 11.0 s
        cfg = _sim_with(faults=FaultConfig(blackout_s=(9.0, 11.0)))
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            res = await run.run_fly(
                mission,
                connect=f"udpout://127.0.0.1:{port}",
                out_dir=tmp_path,
                on_app=lambda a: seen.setdefault("app", a),
            )
            # PX4's side: Hold (ours after the blackout, or its own offboard-loss failsafe)
            await sim.wait_for(lambda s: s.flight_mode in ("HOLD", "LAND"), timeout_s=20)
            return res, sim.flight_mode

    res, mode = run_async(go(), timeout_s=90)
    app = seen["app"]
    assert res.exit_code == options.EXIT_FAILSAFE, res.reason
    assert res.stats["failsafe"]["kind"] in ("telemetry_timeout", "load_timeout")
    assert res.stats["failsafe"]["action"] == "hold"
    # tripped within the 0.3 s timeout (+ one 30 ms staleness check) of the last message
    assert 0.3 <= app.state.outcome.trip_silence_s <= 0.35
    assert mode in ("HOLD", "LAND")
    # the log is intact: rows up to the trip, closed CSV, summary says why
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False and "failsafe" in summary["reason"]
    cols = read_csv(tmp_path / "run.csv")
    assert cols["mode"][-1] == "Track" and len(cols["t_s"]) == summary["rows"]
    msgs = tlog_messages(tmp_path / "flight.tlog")
    # after the trip: a Hold request and no more setpoints
    idx = [
        i
        for i, x in enumerate(msgs)
        if x.get_type() == "COMMAND_LONG" and x.command == 176 and x.param2 == 4 and x.param3 == 3
    ]
    assert idx
    assert not [x for x in msgs[idx[0] :] if x.get_type() == "SET_ATTITUDE_TARGET"]


def test_mode_switched_by_another_client_stops_commanding(tmp_path, run_async):
    from sitl_sim.px4.commander import Mode

    mission = load_mission(SIM1)

    async def go():
        async with SitlServer(_sim_with()) as sim:
            port = sim.local_address[1]
            box: dict = {}

            async def take_over():
                await sim.wait_for(
                    lambda s: (
                        "app" in box
                        and box["app"].state.machine is not None
                        and box["app"].state.machine.mode == "Track"
                    ),
                    timeout_s=60,
                )
                # what a GCS or the pilot's RC switch does: the commander selects Hold
                assert sim.set_mode_as_other_client(Mode.HOLD) == [0]  # MAV_RESULT_ACCEPTED

            task = asyncio.create_task(take_over())
            res = await run.run_fly(
                mission,
                connect=f"udpout://127.0.0.1:{port}",
                out_dir=tmp_path,
                on_app=lambda a: box.setdefault("app", a),
            )
            await task
            return res

    res = run_async(go(), timeout_s=90)
    assert res.exit_code == options.EXIT_MODE_LOST, res.reason
    assert "HOLD" in res.reason
    msgs = tlog_messages(tmp_path / "flight.tlog")
    in_offboard = False
    cut = None
    for i, x in enumerate(msgs):
        if x.get_type() == "HEARTBEAT" and x.get_srcSystem() == 1 and x.get_srcComponent() == 1:
            main = (x.custom_mode >> 16) & 0xFF
            if main == 6:
                in_offboard = True
            elif in_offboard:
                cut = i
                break
    assert cut is not None
    after = msgs[cut + 1 :]
    assert not [x for x in after if x.get_type() == "SET_ATTITUDE_TARGET"]
    assert not [x for x in after if x.get_type() == "COMMAND_LONG" and x.command == 176]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_flight_is_graceful(tmp_path, sig):
    out = tmp_path / "run"
    exe = Path(sys.executable).parent / "companion"
    proc = subprocess.Popen(
        [str(exe), "fly", str(SIM1), "--realtime", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    lines = []
    try:
        deadline = time.monotonic() + 60
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "Setup -> Pull" in line:
                proc.send_signal(sig)
                break
        rest, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(lines) + rest
    assert proc.returncode == 130, (text, err)
    assert f"{signal.Signals(sig).name} received" in text and "vehicle in Hold" in text
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["exit_code"] == 130
    assert len(read_csv(out / "run.csv")["t_s"]) > 10
    assert os.path.getsize(out / "flight.tlog") > 1000


@pytest.mark.slow
def test_lossy_link_real_time_still_completes(tmp_path, run_async, simulate_sim1):
    """5 % packet loss both ways, 2 ms ± 1 ms latency, real time: commands are retried and the
    track error stays within 2x of simulate."""

    async def go():
        cfg = SitlConfig(
            connect="udpin://127.0.0.1:0",
            seed=3,
            faults=FaultConfig(loss_pct=5.0, latency_ms=2.0, jitter_ms=1.0),
        )
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            return await run.run_fly(
                load_mission(SIM1), connect=f"udpout://127.0.0.1:{port}", out_dir=tmp_path
            )

    res = run_async(go(), timeout_s=120)
    check_completed(res, tmp_path, simulate_sim1)


def test_start_yaw_90_deg_agrees_with_simulate(tmp_path, run_async):
    """A heading that is not east: every ENU/NED and FLU/FRD conversion on the way shows up."""
    from companion.offline.simulate import simulate

    text = SIM1.read_text().replace("uav_yaw_deg: 0.0", "uav_yaw_deg: 90.0")
    text = text.replace("vehicle: ../vehicles/", f"vehicle: {REPO / 'config' / 'vehicles'}/")
    assert "uav_yaw_deg: 90.0" in text
    path = tmp_path / "yaw90.yaml"
    path.write_text(text)
    mission = wall_tolerant(load_mission(path))
    sim = simulate(mission, plots=False).summary
    res = run_async(run.run_fly(mission, connect=None, out_dir=tmp_path / "run"), timeout_s=90)
    check_completed(res, tmp_path / "run", sim)
    cols = read_csv(tmp_path / "run" / "run.csv")
    # facing north in ENU: the attitude is a +90 deg turn about up
    w, z = cols["uav_quat_w"][0], cols["uav_quat_z"][0]
    assert abs(abs(w) - abs(z)) < 0.01 and abs(z) > 0.7


def test_a_limit_is_flown_by_the_same_recovery_in_fly_and_simulate(tmp_path, run_async):
    """The flight envelope is checked once (the mode machine, companion.flight.limits) and both
    paths fly its one recovery: Hover → SetDown → Release → Land, at the same times; fly then
    disarms on the ground and exits 'aborted' (the vehicle is never left without a command)."""
    import dataclasses

    from companion.offline.simulate import simulate

    mission = wall_tolerant(load_mission(SIM1))
    mission = dataclasses.replace(mission, limits=dataclasses.replace(mission.limits, swing_max_deg=3.0))
    sim = simulate(mission, plots=False).summary
    lines: list[str] = []
    res = run_async(run.run_fly(mission, connect=None, out_dir=tmp_path, progress=lines.append),
                    timeout_s=120)
    phases = [(p["mode"], round(p["start_s"], 2)) for p in res.summary["phases"]]
    assert [m for m, _ in phases] == [p["mode"] for p in sim["phases"]]
    # the same times to within one 10 ms control step: the inner loop's 4 ms rate-loop samples
    # sit 0 or 2 ms apart in the two (test_bundled_simulator_udp_pymavlink), which can move a
    # dwell-guarded switch by a step; measured 18 Dec: all equal but Done, 19.31 s vs 19.30 s
    # (equal before the gain rule's bandwidth moved 15.5 -> 15.0 rad/s)
    for (mode, t_fly), p in zip(phases, sim["phases"], strict=True):
        assert abs(t_fly - round(p["start_s"], 2)) <= 0.0101, (mode, t_fly, p["start_s"])
    assert [m for m, _ in phases][3:] == ["Track", "Hover", "SetDown", "Release", "Land", "Done"]
    assert "swing" in sim["phases"][3]["reason"] and sim["completed"] is False
    assert res.exit_code == options.EXIT_ABORTED and not res.completed
    assert "landed: disarmed" in lines


# In a fresh process: a hook on numba's dispatcher records every kernel that is loaded or
# compiled (a call no signature matches) after the mission's first control step; then the bundled
# flight. Each such load stops the control loop (0.3 s from numba's cache, seconds when cold).
_LATE_KERNELS_SCRIPT = r"""
import asyncio, json, sys, tempfile
from pathlib import Path
from numba.core import dispatcher
from companion.app import run
from companion.flight import step as step_mod
from companion.mission.load import load_mission

flying = [False]
late = []
_step = step_mod.MissionStep.step
def step(self, state):
    flying[0] = True
    return _step(self, state)
step_mod.MissionStep.step = step
_compile = dispatcher.Dispatcher._compile_for_args
def compile_for_args(self, *args, **kws):
    if flying[0]:
        late.append(f"{self.py_func.__module__}.{self.py_func.__qualname__}")
    return _compile(self, *args, **kws)
dispatcher.Dispatcher._compile_for_args = compile_for_args
with tempfile.TemporaryDirectory() as out:
    res = asyncio.run(run.run_fly(load_mission(sys.argv[1]), connect=None, out_dir=Path(out)))
json.dump({"late": late, "exit_code": res.exit_code, "steps": flying[0]}, sys.stdout)
"""


@pytest.mark.skipif(bool(os.environ.get("CARGO_DQ_NO_JIT")), reason="numba not in use (CARGO_DQ_NO_JIT set)")
@pytest.mark.parametrize("mission", [SIM1, DELIVERY, SIM1.with_name("paper_sim1_preview.yaml")],
                         ids=["paper_sim1", "delivery", "preview"])
def test_no_kernel_is_loaded_once_the_control_loop_runs(mission: Path) -> None:
    """Everything compiled is loaded before the first control step (the controllers, boundary
    and trajectories by build_machine, the run log's row kernels by RunLog, the bundled plant's
    event kernels by Plant): a flight never waits for numba, at its first row or its first
    taut-cable event."""
    done = subprocess.run([sys.executable, "-c", _LATE_KERNELS_SCRIPT, str(mission)], cwd=REPO,
                          capture_output=True, text=True, timeout=300, check=True)
    out = json.loads(done.stdout)
    assert out["steps"] and out["exit_code"] == options.EXIT_COMPLETED, out
    assert out["late"] == [], out
