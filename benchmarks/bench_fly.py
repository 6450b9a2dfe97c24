"""Closed loop over MAVLink against sitl-sim in its own process, in real time.

    python benchmarks/bench_fly.py [--rate 250] [--duration 60] [--backend pymavlink|mavsdk]

Starts `sitl-sim --connect udpin://127.0.0.1:0` (real time, telemetry tick = the control rate,
load ODOMETRY at the control rate) as a subprocess, then flies paper_sim1 with its final Hold
stretched so the closed loop lasts `--duration` seconds of flight, with the same app as
`companion fly --connect udpout://127.0.0.1:PORT --rate HZ`. Reports:
- achieved control rate (setpoints per second of wall time during the mission) and missed
  cycles (no telemetry for 3 periods);
- latency from the triggering telemetry message received (after parsing) to the setpoint sent:
  median and p99 (target p99 ≤ 2 ms);
- CPU of each process (user + system seconds per wall second, i.e. the share of one core).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "config" / "missions" / "paper_sim1.yaml"


def _proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick  # utime + stime


def _start_sim(rate_hz: float, load_compid: int) -> tuple[subprocess.Popen[str], int]:
    exe = Path(sys.executable).parent / "sitl-sim"
    cmd = [
        str(exe) if exe.exists() else "sitl-sim",
        "--connect",
        "udpin://127.0.0.1:0",
        "--tick-rate",
        f"{rate_hz:g}",
        "--load-rate",
        f"{rate_hz:g}",
        "--load-compid",
        str(load_compid),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20.0
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        m = re.search(r"bound [\d.]+:(\d+)", line)
        if m:
            return proc, int(m.group(1))
    proc.kill()
    raise SystemExit(
        f"bench_fly: sitl-sim did not report its port: {proc.stderr.read() if proc.stderr else ''}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of closed loop (≥ 16)")
    ap.add_argument("--backend", default="pymavlink", choices=("pymavlink", "mavsdk"))
    args = ap.parse_args(argv)

    from companion.app.run import run_fly
    from companion.mission.load import load_mission

    mission = load_mission(MISSION)
    base_s = 14.0  # paper_sim1 without its final hold: setup + pull + raise + track ≈ 11.8 s, hold 2 s
    hold_s = max(2.0, args.duration - base_s + 2.0)
    phases = dataclasses.replace(
        mission.phases, hold=dataclasses.replace(mission.phases.hold, duration_s=hold_s)
    )
    mission = dataclasses.replace(
        mission,
        phases=phases,
        sim=dataclasses.replace(mission.sim, duration_max_s=args.duration + 30.0),
    )
    proc, port = _start_sim(args.rate, int(mission.link.load_compid))
    try:
        cpu_sim0, cpu_me0, t0 = _proc_cpu_s(proc.pid), time.process_time(), time.monotonic()
        with tempfile.TemporaryDirectory() as out:
            result = asyncio.run(
                run_fly(
                    mission,
                    connect=f"udpout://127.0.0.1:{port}",
                    backend=args.backend,
                    rate_hz=args.rate,
                    out_dir=Path(out),
                    progress=lambda line: None,
                )
            )
        wall = time.monotonic() - t0
        cpu_sim, cpu_me = _proc_cpu_s(proc.pid) - cpu_sim0, time.process_time() - cpu_me0
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    st = result.stats
    print(f"bench_fly: {args.backend}, {args.rate:g} Hz, paper_sim1 + hold to {args.duration:g} s of flight")
    print(f"  result: {'completed' if result.completed else 'NOT completed'} ({result.reason})")
    print(
        f"  control steps {st.get('steps')}, achieved rate {st.get('achieved_rate_hz', float('nan')):.1f} Hz,"
        f" missed cycles {st.get('missed_cycles')}"
    )
    print(
        f"  latency telemetry -> setpoint: median {st.get('latency_us_median', float('nan')) / 1000:.3f} ms,"
        f" p99 {st.get('latency_us_p99', float('nan')) / 1000:.3f} ms (target p99 <= 2 ms)"
    )
    if "send_done_us_p99" in st:
        print(
            f"  until the library's send call returned (MAVSDK): median "
            f"{st['send_done_us_median'] / 1000:.3f} ms, p99 {st['send_done_us_p99'] / 1000:.3f} ms"
        )
    print(
        f"  of which compute (mode machine + controller + encode + send): median "
        f"{st.get('compute_us_median', float('nan')) / 1000:.3f} ms, "
        f"p99 {st.get('compute_us_p99', float('nan')) / 1000:.3f} ms"
    )
    print(
        f"  CPU: companion {cpu_me / wall * 100:.0f} % of a core, sitl-sim {cpu_sim / wall * 100:.0f} %"
        f" over {wall:.1f} s wall"
    )
    tr = result.summary.get("track") or {}
    if tr.get("load_pos_err_max_m") is not None:
        print(
            f"  track load error max {tr['load_pos_err_max_m']:.4f} m, rms {tr['load_pos_err_rms_m']:.4f} m"
        )
    return 0 if result.completed else 1


if __name__ == "__main__":
    sys.exit(main())
