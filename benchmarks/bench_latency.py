"""Telemetry → setpoint latency of the app on the bundled simulator (lockstep, in-process).

    python benchmarks/bench_latency.py

Flies paper_sim1 with `companion fly` against the bundled sitl-sim (lockstep) and reports the
app's latency from the triggering telemetry message to the setpoint sent (median, p99; the
target p99 < 20 ms that tests/test_app_sequence.py used to assert on the wall clock), as a ratio
against a baseline measured in the same process just before: the p99 round trip of one small
message through the in-memory transport pair and the asyncio loop (what the machine's
scheduling costs, whatever the load).
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "config" / "missions" / "paper_sim1.yaml"
TARGET_P99_US = 20_000.0


async def _baseline_p99_us(n: int = 2000) -> float:
    from companion.link.transport import memory_pair

    a, b = memory_pair()
    lat: list[float] = []

    async def echo() -> None:
        while True:
            b.send_nowait(await b.recv())

    task = asyncio.create_task(echo())
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            a.send_nowait(b"x" * 40)
            await a.recv()
            lat.append((time.perf_counter() - t0) * 1e6)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    lat.sort()
    return lat[int(0.99 * (len(lat) - 1))]


def main() -> int:
    from companion.app.run import run_fly
    from companion.mission.load import load_mission

    base_us = asyncio.run(_baseline_p99_us())
    with tempfile.TemporaryDirectory() as out:
        fly = run_fly(load_mission(MISSION), connect=None, out_dir=Path(out), progress=lambda s: None)
        res = asyncio.run(fly)
    st = res.stats
    med, p99 = float(st["latency_us_median"]), float(st["latency_us_p99"])
    print(f"bench_latency: paper_sim1, bundled simulator (lockstep {st.get('lockstep')}), "
          f"{'completed' if res.completed else 'NOT completed: ' + res.reason}")
    print(f"  baseline: memory-pair round trip p99 {base_us:.1f} us")
    print(f"  app telemetry -> setpoint: median {med:.0f} us ({med / base_us:.1f}x baseline), "
          f"p99 {p99:.0f} us ({p99 / base_us:.1f}x baseline); target p99 < {TARGET_P99_US:.0f} us: "
          f"{'met' if p99 < TARGET_P99_US else 'NOT met'}")
    return 0 if res.completed else 1


if __name__ == "__main__":
    sys.exit(main())
