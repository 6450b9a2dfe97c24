"""The offboard app's sequence and failsafes against a small scripted stand-in autopilot.

The stand-in speaks the lockstep contract of docs/lockstep.md over the in-memory transport
pair: per period it sends the state burst ending with SYSTEM_TIME and waits for the setpoint
stamped with that period (bounded by a wall-clock timeout), so the tests are driven by the
stand-in's own clock, never by sleeps. It answers PARAM, arm and DO_SET_MODE like PX4 (arming
refused until ~1 s of setpoints), and can be scripted to switch mode (another client) or to
black out the link. The mode machine is a stand-in too (the app must not need the real one).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.app import offboard as appmod
from companion.app import options
from companion.flight.mode_state import Transition
from companion.flight.modes import ModeStep
from companion.link.pymavlink_backend import PymavlinkBackend
from companion.link.tlog import TlogWriter, read_tlog
from companion.link.transport import memory_pair
from companion.logs.runlog import RunLog, read_csv
from companion.mission.load import load_mission
from companion.model.state import Command, Reference

MISSION = Path(__file__).parent.parent / "config" / "missions" / "paper_sim1.yaml"
P_MS = 10
# COMMAND_ACK / heartbeat / PARAM waits of the app (wall clock, the app's own design; 1 s is its
# default): 3x the 0.3 s these tests used and 2x the longest stall seen at load 8 (0.44 s), so
# that a descheduled test process does not turn a prompt answer into a timeout (a wall-clock
# bound still: the app has no other clock); tests of a refusal or a silent link pay it per attempt
ACK_TIMEOUT_S = 1.0
ARM_DENIED_TEXT = "Arming denied: Resolve system health failures first; this text is long enough to chunk"


@dataclass
class FakePx4:
    transport: object
    switch_mode_after: int | None = None  # periods after arming at which "another client" selects Hold
    blackout_after: int | None = None  # periods after arming from which nothing is sent any more
    k_armed: int | None = None
    identifies_as_sim: bool = True  # answers sitl-sim's SIM_* parameters
    offboard_refusals: int = 0  # first N OFFBOARD requests: ACCEPTED then TEMPORARILY_REJECTED, mode kept
    arm_denials: int = 0  # first N arm requests: DENIED with a STATUSTEXT
    # a lossy link: every heartbeat for this long (wall time) after OFFBOARD is granted is lost
    heartbeat_gap_s: float = 0.0
    offboard_granted_at: float | None = None
    lose_offboard_heartbeats: bool = False  # every heartbeat that would show OFFBOARD is lost
    switch_k: int | None = None
    blackout_at: int | None = None
    main_mode: int = 4
    sub_mode: int = 3
    armed: bool = False
    k: int = 0
    setpoints: int = 0
    rx: list = field(default_factory=list)  # (period, wall time, message)
    acks: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.load = mavlink.MAVLink(None, srcSystem=1, srcComponent=197)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.loop = asyncio.get_running_loop()

    def send(self, msg, mav=None) -> None:
        self.transport.send_nowait(msg.pack(mav or self.mav))

    def heartbeat(self) -> None:
        t0 = self.offboard_granted_at
        if t0 is not None and self.loop.time() - t0 < self.heartbeat_gap_s:
            return  # lost on the way
        if self.lose_offboard_heartbeats and self.main_mode == 6:
            return
        cm = (self.main_mode << 16) | (self.sub_mode << 24)
        self.send(self.mav.heartbeat_encode(2, 12, 1 + (128 if self.armed else 0), cm, 3))

    def burst(self) -> None:
        t_ms = self.k * P_MS
        if self.k % 50 == 0:
            self.heartbeat()
        z = -1.0 if self.armed else 0.0  # "flying" at 1 m once armed
        self.send(self.mav.attitude_quaternion_encode(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0, 0, 0, 0]))
        self.send(self.mav.local_position_ned_encode(t_ms, 0.0, 0.0, z, 0.0, 0.0, 0.0))
        nan21 = [math.nan] + [0.0] * 20
        self.send(
            self.load.odometry_encode(
                t_ms * 1000,
                1,
                1,
                0.0,
                0.0,
                min(0.0, z + 0.3),
                [1, 0, 0, 0],
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                nan21,
                nan21,
                0,
                6,
                100,
            ),
            self.load,
        )
        self.send(self.mav.system_time_encode(0, t_ms))

    def handle(self, m) -> bool:
        """Process one client message; True when it releases the period."""
        self.rx.append((self.k, self.loop.time(), m))
        kind = m.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.setpoints += 1
            return m.time_boot_ms == self.k * P_MS
        if kind == "PARAM_REQUEST_READ":
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id.decode()
            vals = {
                "SIM_LOCKSTEP": 1.0,
                "SIM_LOCKSTEP_HZ": 100.0,
                "MPC_THR_HOVER": 0.37,
                "SIM_LOAD_COMPID": 197,
            }
            if not self.identifies_as_sim and name.startswith("SIM_"):
                return False
            if name in vals:
                self.send(self.mav.param_value_encode(name.encode(), vals[name], 9, len(vals), 0))
        elif kind == "COMMAND_LONG":
            if m.command == 176 and int(m.param2) == 6 and self.offboard_refusals > 0:
                # what a real PX4 did: two ACKs for one command, the first ACCEPTED; mode unchanged
                self.offboard_refusals -= 1
                self.send(self.mav.command_ack_encode(176, 0, 0, 0, 0, 0))
                self.send(self.mav.command_ack_encode(176, 1, 0, 0, 0, 0))
                self.heartbeat()
                return False
            if m.command == 400 and m.param1 == 1.0 and self.arm_denials > 0:
                self.arm_denials -= 1
                text = ARM_DENIED_TEXT
                for seq, i in enumerate(range(0, len(text), 50)):
                    self.send(self.mav.statustext_encode(3, text[i : i + 50].encode(), 7, seq))
                self.send(self.mav.command_ack_encode(400, 2, 0, 0, 0, 0))
                return False
            if m.command == 400:
                ok = self.main_mode == 6 and self.setpoints >= 100
                result = 0 if ok else 1
                if ok:
                    self.armed = m.param1 == 1.0
                    self.k_armed = self.k
            elif m.command == 176:
                result = 0
                if int(m.param2) == 6 and self.main_mode != 6:
                    self.offboard_granted_at = self.loop.time()
                self.main_mode, self.sub_mode = int(m.param2), int(m.param3)
            else:
                result = 0
            self.acks.append((m.command, result))
            self.send(self.mav.command_ack_encode(m.command, result, 0, 0, 0, 0))
            self.heartbeat()
        return False

    async def run(self) -> None:
        # the clock starts with the first message from the client
        await self._recv_until(lambda m: self.handle(m) or True, 5.0)
        while True:
            since_arm = None if self.k_armed is None else self.k - self.k_armed
            if self.blackout_after is not None and since_arm is not None and since_arm >= self.blackout_after:
                self.blackout_at = self.k
                # record and swallow everything, say nothing, until the client gives up
                await self._recv_until(lambda m: self.rx.append((self.k, self.loop.time(), m)) and False, 5.0)
                return
            if self.switch_mode_after is not None and since_arm == self.switch_mode_after:
                self.switch_k = self.k
                self.main_mode, self.sub_mode = 4, 3
                self.heartbeat()
            self.burst()
            await self._recv_until(self.handle, 1.0)
            self.k += 1

    async def _recv_until(self, pred, timeout_s: float) -> bool:
        try:
            async with asyncio.timeout(timeout_s):
                while True:
                    data = await self.transport.recv()
                    for m in self.parser.parse_buffer(data) or []:
                        if pred(m):
                            return True
        except TimeoutError:
            return False


class StandInMachine:
    """Setup for 0.5 s, Track for 0.5 s, then done; hover thrust throughout."""

    def __init__(self, weight_n: float) -> None:
        self.mode = "setup"
        self.transitions: list[Transition] = [Transition(0.0, "", "setup", "start")]
        self.weight_n = weight_n
        self.abort_reason: str | None = None
        self.times: list[float] = []

    def request_abort(self, reason: str) -> None:
        self.abort_reason = reason

    def step(self, state):
        t = state.t_s
        self.times.append(t)
        if self.mode == "setup" and t >= 0.5:
            self.transitions.append(Transition(t, "setup", "track", "converged"))
            self.mode = "track"
        done = self.mode == "track" and t >= 1.0
        ref = Reference(t, (0.0, 0.0, 0.7), target="load")
        cmd = Command((1.0, 0.0, 0.0, 0.0), self.weight_n)
        return ModeStep(t, self.mode, ref, cmd, done, False, "track finished" if done else "")


async def fly(tmp_path, mission=None, fake_cls=FakePx4, **fake_kw):
    mission = mission or load_mission(MISSION)
    mission = dataclasses.replace(mission, link=dataclasses.replace(mission.link, load_compid=197))
    a, b = memory_pair()
    fake = fake_cls(b, **fake_kw)
    tlog = TlogWriter(tmp_path / "flight.tlog")
    runlog = RunLog(tmp_path, extra_columns=appmod.EXTRA_COLUMNS)
    backend = PymavlinkBackend(transport=a, tlog=tlog)
    opts = options.FlyOptions(
        out_dir=tmp_path,
        rate_hz=100.0,
        bundled=True,
        heartbeat_timeout_s=5.0,
        health_interval_s=60.0,
        command_timeout_s=ACK_TIMEOUT_S,
        safe_mode_budget_s=3.0,
        failsafe_watch_s=3.0,
    )
    machine = StandInMachine(mission.params.m_total_kg * mission.params.g_m_s2)
    lines: list[str] = []
    app = appmod.OffboardApp(
        mission, backend, opts, progress=lines.append, machine=machine, runlog=runlog
    )
    fake_task = asyncio.create_task(fake.run(), name="fake-px4")
    try:
        result = await app.run()
    finally:
        fake_task.cancel()
        await asyncio.gather(fake_task, return_exceptions=True)
        runlog.close(runlog.summarize(completed=result.completed, reason=result.reason))
        tlog.close()
    return result, fake, app, machine, lines


async def fly_bare(tmp_path, mission, before_step=None, *, fake_kw=None, bundled=True, real_hardware=False):
    """Fly the stand-in machine on a bare link (no logs); before_step(state, app, fake), if given,
    runs before each step."""
    mission = dataclasses.replace(mission, link=dataclasses.replace(mission.link, load_compid=197))
    a, b = memory_pair()
    fake = FakePx4(b, **(fake_kw or {}))
    backend = PymavlinkBackend(transport=a)
    opts = options.FlyOptions(
        out_dir=tmp_path,
        rate_hz=100.0,
        bundled=bundled,
        real_hardware=real_hardware,
        health_interval_s=60.0,
        command_timeout_s=ACK_TIMEOUT_S,
    )
    machine = StandInMachine(mission.params.m_total_kg * 9.81)
    machine_step = machine.step

    def step(state):
        before_step(state, app, fake)
        return machine_step(state)

    if before_step is not None:
        machine.step = step
    app = appmod.OffboardApp(mission, backend, opts, progress=lambda s: None, machine=machine)
    fake_task = asyncio.create_task(fake.run())
    try:
        res = await app.run()
    finally:
        fake_task.cancel()
        await asyncio.gather(fake_task, return_exceptions=True)
    return res, fake


def sent_by_client(fake, kind):
    return [(k, t, m) for k, t, m in fake.rx if m.get_type() == kind]


def test_full_sequence_completes(tmp_path, run_async):
    result, fake, app, machine, lines = run_async(fly(tmp_path), timeout_s=30)
    assert result.exit_code == options.EXIT_COMPLETED, (result.reason, lines)
    assert result.completed
    # ≥ 1 s of setpoints before the OFFBOARD request (100 periods of 10 ms in the fake's clock)
    cmds = sent_by_client(fake, "COMMAND_LONG")
    k_offboard = next(k for k, _, m in cmds if m.command == 176 and m.param2 == 6)
    first_sp = sent_by_client(fake, "SET_ATTITUDE_TARGET")[0][0]
    assert k_offboard - first_sp >= 100
    # arm came after OFFBOARD and was accepted
    k_arm = next(k for k, _, m in cmds if m.command == 400 and m.param1 == 1)
    assert k_arm >= k_offboard and fake.armed is True
    # the mission was stepped once per period, from t = 0, with the hover thrust from PARAM
    dts = [b_ - a_ for a_, b_ in zip(machine.times, machine.times[1:])]
    assert machine.times[0] == 0.0 and all(abs(d - 0.01) < 1e-9 for d in dts)
    assert app.state.mapper.thr_hover == pytest.approx(0.37)
    # after completion in the air: Hold requested and seen in the heartbeat
    assert (fake.main_mode, fake.sub_mode) == (4, 3)
    assert any("setup -> track" in ln for ln in lines)
    # GCS-type heartbeat sent
    hbs = sent_by_client(fake, "HEARTBEAT")
    assert hbs and all(m.type == 6 for _, _, m in hbs)
    # logs: CSV rows at the control rate with the thrust columns; tlog holds both directions
    cols = read_csv(tmp_path / "run.csv")
    assert len(cols["t_s"]) == len(machine.times)
    assert set(cols["mode"]) == {"setup", "track"}
    assert cols["thrust_norm"][0] == pytest.approx(0.37 * 0.75 / 0.7, rel=1e-6)
    srcs = {(p[5], p[6]) for _, p in read_tlog(tmp_path / "flight.tlog")}
    assert (1, 1) in srcs and (1, 197) in srcs and (246, 191) in srcs
    # measured on every step; its size (target p99 < 20 ms) is machine speed: benchmarks/bench_latency.py
    assert 0 < result.stats["latency_us_median"] <= result.stats["latency_us_p99"] < math.inf


def test_another_client_switching_mode_stops_commanding(tmp_path, run_async):
    # the mission lasts 100 periods from arming: switch to Hold 40 periods in
    result, fake, _app, machine, lines = run_async(fly(tmp_path, switch_mode_after=40), timeout_s=30)
    assert result.exit_code == options.EXIT_MODE_LOST, (result.reason, lines)
    assert "another client" in result.reason
    sps = sent_by_client(fake, "SET_ATTITUDE_TARGET")
    k = fake.switch_k
    assert k is not None
    # nothing commanded after the heartbeat that showed Hold (sent at the start of period k)
    assert max(kk for kk, _, _ in sps) < k
    # and the companion did not fight back with a mode command
    assert not [m for kk, _, m in sent_by_client(fake, "COMMAND_LONG") if kk >= k]
    assert machine.abort_reason is not None


def test_blackout_mid_mission_trips_within_timeout_and_commands_hold(tmp_path, run_async):
    result, fake, _app, _machine, lines = run_async(fly(tmp_path, blackout_after=40), timeout_s=30)
    assert result.exit_code == options.EXIT_FAILSAFE, (result.reason, lines)
    assert "telemetry_timeout" in result.reason or "load_timeout" in result.reason
    rx = fake.rx
    kb = fake.blackout_at
    t_last_burst = max(t for k, t, _ in rx if k == kb - 1)  # last period the client saw
    # first mode command after the blackout: Hold (AUTO / LOITER), within 0.3 s + slack
    hold = [(t, m) for k, t, m in rx if m.get_type() == "COMMAND_LONG" and m.command == 176 and k >= kb]
    assert hold and (hold[0][1].param2, hold[0][1].param3) == (4, 3)
    assert hold[0][0] - t_last_burst < 0.3 + 0.1
    # streaming stopped at the trip
    t_trip = hold[0][0]
    assert not [t for k, t, m in rx if m.get_type() == "SET_ATTITUDE_TARGET" and t > t_trip]
    # the log is intact and closed
    cols = read_csv(tmp_path / "run.csv")
    assert len(cols["t_s"]) > 10


@pytest.mark.parametrize("on_interrupt", ["hold", "land"])
def test_interrupt_mid_flight_holds_then_the_users_choice(tmp_path, run_async, on_interrupt):
    def interrupt(state, app, fake):
        if state.t_s >= 0.3:
            app.request_interrupt("SIGINT received")

    mission = load_mission(MISSION)
    mission = dataclasses.replace(
        mission, failsafes=dataclasses.replace(mission.failsafes, on_interrupt=on_interrupt)
    )

    result, fake = run_async(fly_bare(tmp_path, mission, interrupt), timeout_s=30)
    assert result.exit_code == options.EXIT_INTERRUPTED
    modes = [
        (int(m.param2), int(m.param3)) for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 176
    ]
    # Hold first, always; then Land only if the user chose it
    assert (
        modes[-2:] == [(6, 0), (4, 3)] if on_interrupt == "hold" else modes[-3:] == [(6, 0), (4, 3), (4, 6)]
    )
    assert (fake.main_mode, fake.sub_mode) == ((4, 3) if on_interrupt == "hold" else (4, 6))
    # no setpoint after the interrupt was handled
    sps = sent_by_client(fake, "SET_ATTITUDE_TARGET")
    first_hold = next(
        t for _, t, m in fake.rx if m.get_type() == "COMMAND_LONG" and m.command == 176 and m.param2 == 4
    )
    assert not [t for _, t, _ in sps if t > first_hold]


def test_unknown_vehicle_needs_the_real_hardware_flag(tmp_path, run_async):
    def go(real_hardware: bool):
        return fly_bare(
            tmp_path,
            load_mission(MISSION),
            fake_kw={"identifies_as_sim": False},
            bundled=False,
            real_hardware=real_hardware,
        )

    res, fake = run_async(go(False), timeout_s=30)
    assert res.exit_code == options.EXIT_USAGE
    assert "--real-hardware" in res.reason
    assert not fake.armed and fake.setpoints == 0
    res, fake = run_async(go(True), timeout_s=30)
    # with the flag it flies (the stand-in is not in lockstep for an unknown vehicle: real-time path)
    assert res.exit_code == options.EXIT_COMPLETED, res.reason


def test_duplicate_acks_and_denials_are_judged_by_heartbeat_with_bounded_retries(tmp_path, run_async):
    result, fake, _app, _machine, lines = run_async(
        fly(tmp_path, offboard_refusals=1, arm_denials=1), timeout_s=30
    )
    assert result.exit_code == options.EXIT_COMPLETED, (result.reason, lines)
    # the ACCEPTED first ACK did not fool it: it retried OFFBOARD once, and arming once
    offboard_reqs = [
        m for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 176 and m.param2 == 6
    ]
    arm_reqs = [m for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 400 and m.param1 == 1]
    assert len(offboard_reqs) >= 2 and len(arm_reqs) >= 2
    assert any("offboard: attempt 1/3" in ln and "still shows HOLD" in ln for ln in lines)
    # the chunked STATUSTEXT arrives joined, as one line, and is quoted in the arm message
    full = ARM_DENIED_TEXT
    assert f"vehicle: {full}" in lines
    assert any(ln.startswith("arm: attempt 1/3: ACK DENIED") and full in ln for ln in lines)


def test_a_granted_offboard_is_confirmed_by_a_late_heartbeat_without_asking_again(tmp_path, run_async):
    """Heartbeats lost for 1.5 s after OFFBOARD is granted (a lossy link, PX4's 1 Hz heartbeat):
    the one request stands, confirmed by the first heartbeat that gets through, instead of being
    read as a refusal after 1 s and asked again (three such attempts ended flights on a 30 %-loss
    link)."""
    result, fake, _app, _machine, lines = run_async(fly(tmp_path, heartbeat_gap_s=1.5), timeout_s=30)
    assert result.exit_code == options.EXIT_COMPLETED, (result.reason, lines)
    offboard_reqs = [
        m for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 176 and m.param2 == 6
    ]
    assert fake.offboard_granted_at is not None and len(offboard_reqs) == 1, lines
    assert not any("offboard: attempt" in ln for ln in lines)


def test_offboard_never_granted_gives_a_clear_error(tmp_path, run_async):
    result, fake, _app, _machine, _lines = run_async(fly(tmp_path, offboard_refusals=99), timeout_s=30)
    assert result.exit_code == options.EXIT_ERROR
    assert "refused OFFBOARD after retries" in result.reason
    assert not fake.armed
    cmds = sent_by_client(fake, "COMMAND_LONG")
    modes = [(int(m.param2), int(m.param3)) for _, _, m in cmds if m.command == 176]
    # three OFFBOARD requests (each ACKed ACCEPTED), then Hold: an accepted request may have
    # switched the vehicle whatever the heartbeat said, so the sequence leaves it in Hold
    assert modes == [(6, 0)] * 3 + [(4, 3)], modes
    assert (fake.main_mode, fake.sub_mode) == (4, 3)


def test_offboard_granted_but_never_seen_ends_in_a_confirmed_hold(tmp_path, run_async):
    """The vehicle switches to OFFBOARD, but no heartbeat showing it gets through: the sequence
    gives up after its retries, and since the vehicle may be in OFFBOARD with the stream stopped,
    it commands Hold and waits for a heartbeat that comes after that request (the stale one
    already says HOLD and must not count)."""
    flight = fly(tmp_path, lose_offboard_heartbeats=True)
    result, fake, _app, _machine, lines = run_async(flight, timeout_s=40)
    assert result.exit_code == options.EXIT_ERROR and "refused OFFBOARD" in result.reason, result.reason
    holds = [m for _, _, m in sent_by_client(fake, "COMMAND_LONG") if m.command == 176 and m.param2 == 4]
    assert fake.offboard_granted_at is not None and holds
    assert (fake.main_mode, fake.sub_mode) == (4, 3) and not fake.armed
    assert any(ln.startswith("vehicle in Hold (heartbeat: HOLD") for ln in lines), lines


def test_mission_path_outside_the_geofence_is_refused_before_arming(tmp_path, run_async):
    from companion.mission.schema import Geofence

    mission = load_mission(MISSION)
    # the Table I track climbs the load to about 1.86 m: a 1.5 m ceiling must refuse the mission
    fence = Geofence(min_enu_m=(-5.0, -5.0, -0.5), max_enu_m=(10.0, 10.0, 1.5))
    mission = dataclasses.replace(mission, limits=dataclasses.replace(mission.limits, geofence=fence))
    result, fake, _app, machine, _lines = run_async(fly(tmp_path, mission=mission), timeout_s=30)
    assert result.exit_code == options.EXIT_USAGE
    assert "pre-flight check failed" in result.reason and "outside the geofence" in result.reason
    assert "track" in result.reason
    assert not fake.armed and not machine.times


def test_second_interrupt_leaves_without_waiting(tmp_path, run_async):
    async def go():
        loop = asyncio.get_running_loop()
        t_second: list[float] = []

        def interrupt_twice(state, app, fake):
            def second() -> None:
                t_second.append(loop.time())
                app.request_interrupt("SIGINT received")

            if state.t_s >= 0.3 and not t_second and app.state.outcome.interrupt_reason is None:
                fake.blackout_after = 0  # the vehicle falls silent: Hold will never be confirmed
                app.request_interrupt("SIGINT received")
                loop.call_later(0.05, second)

        res, _fake = await fly_bare(tmp_path, load_mission(MISSION), interrupt_twice)
        return res, loop.time() - t_second[0]

    res, after_second_s = run_async(go(), timeout_s=30)
    assert res.exit_code == options.EXIT_INTERRUPTED
    assert "twice" in res.reason
    # it left before even the first unconfirmed Hold attempt could time out (3 attempts would
    # take 3 x 2 x ACK_TIMEOUT_S on this silent link)
    assert after_second_s < ACK_TIMEOUT_S
