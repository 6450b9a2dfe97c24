# ruff: noqa: T201  (a measuring script: it prints its figures)
"""Issue 12, a bad radio: paper_sim1 flown by `fly` against the stand-in (real time, in-process,
udpin on 127.0.0.1) with the stand-in's fault injection, seeds 0..N-1.

    .venv/bin/python docs/experiments/issue12_bad_radio.py [--seeds 10] [--conditions nominal,l20,l30]
        [--out runs/issue12_bad_radio] [--rate-ff lead|none]

Conditions: nominal (no faults); l20 = 20 % loss both ways + 20 ms ± 5 ms latency; l30 = 30 %
loss both ways + 20 ms ± 5 ms. Prints one line per flight and a table per condition: flights
completed, Track error (max and RMS of the load position, m) against the nominal median, how
each flight ended, and whether the logs of every flight are there (run.csv, flight.tlog,
summary.json). Each flight's logs stay in OUT/<condition>-seed<k>/.
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import json
import statistics
import time
from pathlib import Path
from unittest import mock

from companion.app import run as run_mod
from companion.app.options import FlyOptions
from companion.app.run import run_fly
from companion.mission.load import load_mission
from sitl_sim.plant.faults import FaultConfig
from sitl_sim.server import SitlConfig, SitlServer

ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "config" / "missions" / "paper_sim1.yaml"
CONDITIONS = {
    "nominal": FaultConfig(),
    "l20": FaultConfig(loss_pct=20.0, latency_ms=20.0, jitter_ms=5.0),
    "l30": FaultConfig(loss_pct=30.0, latency_ms=20.0, jitter_ms=5.0),
}


async def fly_once(cond: str, seed: int, out: Path, rate_ff: str) -> dict:
    mission = load_mission(SIM1)
    cfg = SitlConfig(
        connect="udpin://127.0.0.1:0",
        seed=seed,
        vehicle=mission.vehicle,
        scenario=mission.scenario,
        faults=CONDITIONS[cond],
    )
    async with SitlServer(cfg) as sim:
        port = sim.local_address[1]
        # the body-rate feed-forward path (FlyOptions.rate_ff, "lead" by default) for a comparison
        with mock.patch.object(run_mod, "FlyOptions", functools.partial(FlyOptions, rate_ff=rate_ff)):
            res = await run_fly(mission, connect=f"udpout://127.0.0.1:{port}", out_dir=out)
    s = res.summary
    tr = s.get("track") or {}
    logs_ok = all((out / n).is_file() and (out / n).stat().st_size > 0 for n in ("run.csv", "flight.tlog"))
    logs_ok = logs_ok and json.loads((out / "summary.json").read_text())["exit_code"] == res.exit_code
    link = s.get("link", {})
    return {
        "cond": cond,
        "seed": seed,
        "completed": res.completed,
        "exit_code": res.exit_code,
        "reason": res.reason,
        "err_max_m": tr.get("load_pos_err_max_m"),
        "err_rms_m": tr.get("load_pos_err_rms_m"),
        "rate_vehicle_hz": link.get("rate_achieved_hz"),
        "setpoints_sent": link.get("setpoints_sent"),
        "logs_ok": logs_ok,
        "final_mode": (s.get("phases") or [{}])[-1].get("mode"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--conditions", default="nominal,l20,l30")
    ap.add_argument("--out", default="runs/issue12_bad_radio")
    ap.add_argument("--rate-ff", default="lead", choices=("lead", "none"))
    ap.add_argument("--nominal-err-m", type=float, default=None,
                    help="the nominal Track error to compare with when 'nominal' is not flown")
    args = ap.parse_args()
    rows: list[dict] = []
    for cond in args.conditions.split(","):
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            r = asyncio.run(fly_once(cond, seed, Path(args.out) / f"{cond}-seed{seed}", args.rate_ff))
            r["wall_s"] = round(time.perf_counter() - t0, 1)
            rows.append(r)
            print(json.dumps(r), flush=True)
    nominal = [r["err_max_m"] for r in rows if r["cond"] == "nominal" and r["completed"] and r["err_max_m"]]
    ref = statistics.median(nominal) if nominal else args.nominal_err_m
    print("\ncondition | completed | Track err max, median / worst (m), every flight that tracked "
          "| worst / nominal median | control rate (vehicle clock) | how they ended | logs all there")
    for cond in args.conditions.split(","):
        rs = [r for r in rows if r["cond"] == cond]
        done = [r for r in rs if r["completed"]]
        errs = [r["err_max_m"] for r in rs if r["err_max_m"] is not None]
        med = statistics.median(errs) if errs else float("nan")
        worst = max(errs) / ref if errs and ref else float("nan")
        rates = [r["rate_vehicle_hz"] for r in rs if r["rate_vehicle_hz"]]
        ends: dict[str, int] = {}
        for r in rs:
            k = r["reason"].split(":")[0]
            ends[k] = ends.get(k, 0) + 1
        print(
            f"{cond} | {len(done)}/{len(rs)} | {med:.3f} / {max(errs, default=float('nan')):.3f} | "
            f"{worst:.1f} | {statistics.median(rates) if rates else float('nan'):.0f} Hz | {ends} | "
            f"{all(r['logs_ok'] for r in rs)}"
        )

if __name__ == "__main__":
    main()
