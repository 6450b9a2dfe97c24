"""Benchmark of the sitl-sim MAVLink shell, with the simulator in its own process.

    python benchmarks/bench_sitl.py [--duration S] [--lockstep-seconds S] [--physics-dt DT]
                                    [--only realtime|lockstep] [--repeat N] [--pin CPU]

1. Real time: the client asks for ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY and the
   load's ODOMETRY at 250 Hz (SET_MESSAGE_INTERVAL) and streams SET_ATTITUDE_TARGET at 250 Hz
   (hovering the vehicle in OFFBOARD) for S wall seconds (default 60). Reported: achieved
   receive rate per message, sim-clock rate vs wall, setpoints the sim received, and the CPU
   of the sim process (from /proc, user+system) as a fraction of one core.
2. Lockstep closed loop at 100 Hz with a trivial client (P on altitude, one setpoint per
   burst): real-time factor = sim seconds / wall seconds (target >= 20), CPU of both processes.
3. The same loop in one process over the in-memory pair (no scheduling between processes).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from companion.link.transport import Transport, open_transport

ROOT = Path(__file__).resolve().parent.parent
Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
NAN = float("nan")


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Client:
    def __init__(self, transport) -> None:  # type: ignore[no-untyped-def]
        self.t = transport
        self.out: list[bytes] = []
        sink = type("Sink", (), {"write": lambda _s, b: self.out.append(bytes(b))})()
        self.mav = mavlink.MAVLink(sink, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.counts: Counter[tuple[str, int]] = Counter()
        self.latest: dict[str, object] = {}
        self.acks: list[object] = []

    def flush(self) -> None:
        out, self.out = self.out, []
        for b in out:
            self.t.send_nowait(b)

    def drain(self) -> list[object]:
        got = []
        while (data := self.t.recv_nowait()) is not None:
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.counts[(m.get_type(), m.get_srcComponent())] += 1
                self.latest[m.get_type()] = m
                if m.get_type() == "COMMAND_ACK":
                    self.acks.append(m)
                got.append(m)
        return got

    async def command(self, cmd: int, *p: float, comp: int = 1, timeout_s: float = 5.0) -> int:
        params = [float(v) for v in p] + [NAN] * (7 - len(p))
        n = len(self.acks)
        self.mav.send(self.mav.command_long_encode(1, comp, cmd, 0, *params))
        self.flush()
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            self.drain()
            for a in self.acks[n:]:
                if a.command == cmd:  # type: ignore[attr-defined]
                    return a.result  # type: ignore[attr-defined]
            await asyncio.sleep(0.002)
        raise TimeoutError(f"no ACK for command {cmd}")


def start_sim(port: int, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sitl_sim.cli", "--connect", f"udpout://127.0.0.1:{port}", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def stop_sim(p: subprocess.Popen[str]) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def thrust_for(c: Client, z_target: float, hover: float) -> float:
    lp = c.latest.get("LOCAL_POSITION_NED")
    z, vz = (-lp.z, -lp.vz) if lp is not None else (0.0, 0.0)  # type: ignore[attr-defined]
    return min(0.8, max(0.1, hover + 0.1 * (z_target - z) - 0.1 * vz))


async def _hello(c: Client) -> None:
    """Wait (15 s at most) for the simulator's first heartbeat, which tells udpin its address,
    then answer with ours (a GCS)."""
    t_end = time.monotonic() + 15
    while not c.counts[("HEARTBEAT", 1)]:
        if time.monotonic() > t_end:
            raise TimeoutError("no heartbeat from sitl-sim")
        c.drain()
        await asyncio.sleep(0.01)
    c.mav.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))
    c.flush()


async def realtime(duration_s: float, physics_dt: float) -> None:
    tr = await open_transport("udpin://127.0.0.1:0")
    c = Client(tr)
    sim = start_sim(tr.local_address[1], "--physics-dt", str(physics_dt))
    try:
        await _hello(c)
        for mid in (31, 32, 331):
            assert await c.command(511, mid, 4000) == 0
        assert await c.command(511, 331, 4000, comp=197) == 0
        hover = 0.41
        period = 1.0 / 250.0
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        k = 0
        armed = False
        measuring = False
        base: Counter[tuple[str, int]] = Counter()
        cpu0 = w0 = 0.0
        tb0 = 0
        sent = 0
        while True:
            now = loop.time()
            c.drain()
            ms = c.latest["ATTITUDE_QUATERNION"].time_boot_ms if "ATTITUDE_QUATERNION" in c.latest else 0
            thr = thrust_for(c, 1.5, hover) if armed else 0.0
            c.mav.send(c.mav.set_attitude_target_encode(ms, 1, 1, 7, list(Q_LEVEL_EAST), 0, 0, 0, thr))
            c.flush()
            sent += 1
            if not armed and now - t0 > 1.5:
                assert await c.command(176, 1, 6) == 0
                assert await c.command(400, 1) == 0
                armed = True
                t_meas = loop.time() + 3.0  # measure after take-off
            if armed and not measuring and now >= t_meas:
                measuring = True
                base = Counter(c.counts)
                cpu0, w0, tb0, sent0 = cpu_s(sim.pid), now, ms, sent
            if measuring and now - w0 >= duration_s:
                break
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * period - loop.time()))
        wall = loop.time() - w0
        cpu = cpu_s(sim.pid) - cpu0
        print(
            f"real time, {wall:.1f} s wall, telemetry 250 Hz requested, "
            f"setpoints {(sent - sent0) / wall:.1f} Hz sent"
        )
        for key in [
            ("ATTITUDE_QUATERNION", 1),
            ("LOCAL_POSITION_NED", 1),
            ("ODOMETRY", 1),
            ("ODOMETRY", 197),
            ("HEARTBEAT", 1),
        ]:
            print(f"  {key[0]:<20} comp {key[1]:<3} {(c.counts[key] - base[key]) / wall:8.1f} Hz")
        sim_rate = (c.latest["ATTITUDE_QUATERNION"].time_boot_ms - tb0) / 1000.0 / wall  # type: ignore[attr-defined]
        print(f"  sim clock / wall clock = {sim_rate:.3f}")
        print(f"  sitl-sim CPU = {cpu / wall * 100:.1f} % of one core (user+system)")
        lp = c.latest["LOCAL_POSITION_NED"]
        print(f"  vehicle altitude at the end {-lp.z:.2f} m (target 1.5)")  # type: ignore[attr-defined]
    finally:
        stop_sim(sim)
        tr.close()


async def _drive_lockstep(c: Client, tr: Transport, n_periods: int) -> None:
    """Answer n_periods lockstep bursts (each ends with SYSTEM_TIME): arm and take off at periods
    110/111, then hold 1.5 m with a level attitude target facing east."""
    k = 0
    pending_cmds = {110: (176, 1, 6), 111: (400, 1)}
    while k < n_periods:
        data = await tr.recv_until(asyncio.get_running_loop().time() + 10.0)
        if data is None:
            raise TimeoutError("no burst from sitl-sim within 10 s")
        for m in c.parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            c.latest[m.get_type()] = m
            if m.get_type() == "SYSTEM_TIME":
                if k in pending_cmds:
                    cmd, *p = pending_cmds[k]
                    c.mav.send(c.mav.command_long_encode(1, 1, cmd, 0, *p, *[NAN] * (7 - len(p))))
                thr = thrust_for(c, 1.5, 0.41) if k > 111 else 0.0
                c.mav.send(
                    c.mav.set_attitude_target_encode(
                        m.time_boot_ms, 1, 1, 7, list(Q_LEVEL_EAST), 0, 0, 0, thr
                    )
                )
                c.flush()
                k += 1


async def lockstep(sim_seconds: float, physics_dt: float) -> float:
    tr = await open_transport("udpin://127.0.0.1:0")
    c = Client(tr)
    sim = start_sim(
        tr.local_address[1], "--lockstep", "--lockstep-rate", "100", "--physics-dt", str(physics_dt)
    )
    try:
        await _hello(c)
        n_periods = int(sim_seconds * 100)
        w0 = time.perf_counter()
        cpu_sim0, cpu_me0 = cpu_s(sim.pid), time.process_time()
        await _drive_lockstep(c, tr, n_periods)
        wall = time.perf_counter() - w0
        cpu_sim, cpu_me = cpu_s(sim.pid) - cpu_sim0, time.process_time() - cpu_me0
        lp = c.latest["LOCAL_POSITION_NED"]
        print(
            f"lockstep 100 Hz, {n_periods / 100:.0f} s sim in {wall:.2f} s wall: real-time factor "
            f"{n_periods / 100 / wall:.1f}x (target >= 20x), physics dt {physics_dt * 1000:g} ms"
        )
        print(
            f"  CPU: sitl-sim {cpu_sim / wall * 100:.0f} % of a core ({cpu_sim / n_periods * 1e6:.0f} us per "
            f"period), client {cpu_me / wall * 100:.0f} % ({cpu_me / n_periods * 1e6:.0f} us); "
            f"altitude at the end {-lp.z:.2f} m (target 1.5)"  # type: ignore[attr-defined]
        )
        return n_periods / 100 / wall
    finally:
        stop_sim(sim)
        tr.close()


async def lockstep_in_process(sim_seconds: float, physics_dt: float) -> None:
    """The same closed loop with the simulator in this process over the in-memory pair: what the
    two sides cost without the operating system's scheduling between two processes."""
    from companion.link.transport import memory_pair
    from sitl_sim.server import SitlConfig, SitlServer

    a, b = memory_pair()
    cfg = SitlConfig(connect="udpin://127.0.0.1:0", lockstep=True, physics_dt_s=physics_dt)
    c = Client(b)
    async with SitlServer(cfg, transport=a) as sim:
        c.mav.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))
        c.flush()
        n_periods = int(sim_seconds * 100)
        w0 = time.perf_counter()
        await _drive_lockstep(c, b, n_periods)
        wall = time.perf_counter() - w0
        print(
            f"lockstep 100 Hz in one process (memory pair): {n_periods / 100:.0f} s sim in {wall:.2f} s "
            f"wall: real-time factor {n_periods / 100 / wall:.1f}x; "
            f"altitude {sim.plant.state.uav_pos_enu_m[2]:.2f} m"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="real-time measurement, wall seconds (60)")
    ap.add_argument("--lockstep-seconds", type=float, default=20.0, help="lockstep run, sim seconds (20)")
    ap.add_argument("--physics-dt", type=float, default=0.001, help="physics step of the simulator (0.001)")
    ap.add_argument("--only", choices=("realtime", "lockstep"), help="run one part only")
    ap.add_argument("--repeat", type=int, default=1, help="lockstep runs (between processes) to repeat (1)")
    ap.add_argument(
        "--pin",
        type=int,
        metavar="CPU",
        help="run client and simulator on this one CPU for the lockstep part (a strictly alternating "
        "loop; saves the cross-core wake-ups)",
    )
    args = ap.parse_args()
    if args.only != "lockstep":
        asyncio.run(realtime(args.duration, args.physics_dt))
    if args.only == "realtime":
        return
    if args.pin is not None:
        os.sched_setaffinity(0, {args.pin})  # inherited by the simulator process
        print(f"both processes pinned to CPU {args.pin}")
    n_runs = max(1, args.repeat)
    factors = [asyncio.run(lockstep(args.lockstep_seconds, args.physics_dt)) for _ in range(n_runs)]
    if len(factors) > 1:
        factors.sort()
        print(
            f"lockstep real-time factor over {len(factors)} runs: min {factors[0]:.1f}x, "
            f"median {factors[len(factors) // 2]:.1f}x, max {factors[-1]:.1f}x"
        )
    asyncio.run(lockstep_in_process(args.lockstep_seconds, args.physics_dt))


if __name__ == "__main__":
    main()
