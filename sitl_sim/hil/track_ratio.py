"""The companion's Track error on the real PX4 against the bundled stand-in, over several flights.

    python -m sitl_sim.hil.track_ratio --px4 DIR MISSION.yaml [--runs 4] [--instance 8]
        [--sensors default|quiet|no-imu-noise|no-bias|no-mocap-noise] [--seed S] [--truth] [--out DIR]

Each run starts PX4 (`HilSession`: our physics in lockstep, mocap), waits for "Ready for
takeoff", runs `companion fly MISSION --connect udpin://127.0.0.1:14540+N --real-hardware
--target-system N+1` as a user does (its own process) and reads its summary.json and run.csv.
The stand-in's figure is `companion.offline.simulate` on the same mission (the bundled
`companion fly` is within 1 mm of it: the 4 ms rate-loop samples' phase, tests/test_fly_e2e.py).
Per run: Track load error max and RMS, their ratio to the stand-in's, the mean Track error
(x, y) and the lag d of a least-squares fit error ≈ −d · v_ref + c on the Track rows.
`--sensors` switches parts of the HIL sensor noise off (the stand-in has none); run k draws it
with seed S + k. `--truth` adds the HIL side's truth
of every 4 ms step to each run folder (truth.csv, `sitl_sim.hil.truth_log`), which
`sitl_sim.hil.track_compare` lays beside the companion's run.csv. Prints one line per flight;
the run folders stay in --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sitl_sim.hil.sensors import NoiseConfig

if TYPE_CHECKING:
    from sitl_sim.hil.session import HilSession

__all__ = ["SENSOR_VARIANTS", "TrackFigures", "main", "track_figures"]

ROOT = Path(__file__).resolve().parents[2]

SENSOR_VARIANTS: dict[str, NoiseConfig] = {
    "default": NoiseConfig(),
    "quiet": NoiseConfig(accel_m_s2=0.0, gyro_rad_s=0.0, accel_bias_m_s2=0.0, gyro_bias_rad_s=0.0,
                         mag_gauss=0.0, baro_hpa=0.0, mocap_pos_m=0.0),
    "no-imu-noise": NoiseConfig(accel_m_s2=0.0, gyro_rad_s=0.0),
    "no-bias": NoiseConfig(accel_bias_m_s2=0.0, gyro_bias_rad_s=0.0),
    "no-mocap-noise": NoiseConfig(mocap_pos_m=0.0),
}


@dataclass(frozen=True, slots=True)
class TrackFigures:
    max_m: float
    rms_m: float
    mean_xy_m: tuple[float, float]
    lag_s: float


def track_figures(run_dir: Path) -> TrackFigures:
    """Track figures of one run folder (summary.json + run.csv)."""
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = summary.get("track") or {}
    with (run_dir / "run.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["mode"] == "Track"]
    if not rows or "load_pos_err_max_m" not in tr:
        return TrackFigures(math.nan, math.nan, (math.nan, math.nan), math.nan)
    e = np.array([[float(r[f"pos_err_enu_m_{a}"]) for a in "xy"] for r in rows])
    v = np.array([[float(r[f"ref_vel_enu_m_s_{a}"]) for a in "xy"] for r in rows])
    a = np.column_stack([-v.reshape(-1), np.tile(np.eye(2), (len(rows), 1))])
    sol = np.linalg.lstsq(a, e.reshape(-1), rcond=None)[0]
    mean = e.mean(axis=0)
    return TrackFigures(float(tr["load_pos_err_max_m"]), float(tr["load_pos_err_rms_m"]),
                        (float(mean[0]), float(mean[1])), float(sol[0]))


def _line(label: str, f: TrackFigures, ref: TrackFigures | None, extra: str = "") -> str:
    ratio = f" ratio {f.max_m / ref.max_m:.2f}," if ref is not None and ref.max_m > 0 else ""
    return (f"{label}: Track max {f.max_m:.4f} m, RMS {f.rms_m:.4f} m,{ratio} mean "
            f"({f.mean_xy_m[0]:+.4f}, {f.mean_xy_m[1]:+.4f}) m, lag {1000 * f.lag_s:.1f} ms{extra}")


def _standin(mission: Path, out: Path) -> TrackFigures:
    from companion.mission.load import load_mission
    from companion.offline.simulate import simulate

    simulate(load_mission(mission), plots=False, out_dir=out)
    return track_figures(out)


def _px4_flight(px4_dir: str, instance: int, mission: Path, noise: NoiseConfig,
                out: Path, seed: int, truth: bool = False) -> tuple[int, str, float]:
    from sitl_sim.hil.session import HilSession
    from sitl_sim.hil.truth_log import TruthLog

    truth_log = TruthLog() if truth else None
    try:
        session = HilSession(px4_dir, instance, noise=noise, seed=seed, on_step=truth_log)
        return _fly_in_session(session, instance, mission, out)
    finally:
        if truth_log is not None:
            truth_log.write(out / "truth.csv")


def _fly_in_session(session_cm: HilSession, instance: int, mission: Path,
                    out: Path) -> tuple[int, str, float]:
    with session_cm as session:
        deadline = time.monotonic() + 90.0
        while "Ready for takeoff" not in session.px4.log_text():
            session.check()
            if time.monotonic() > deadline:
                raise TimeoutError("PX4 not ready for takeoff within 90 s")
            time.sleep(0.2)  # PX4's console log is a file: nothing to wait on
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "companion.cli", "fly", str(mission), "--connect",
               f"udpin://127.0.0.1:{14540 + instance}", "--real-hardware", "--target-system",
               str(instance + 1), "--out", str(out)]
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
        wall = time.monotonic() - t0
    last = (p.stdout.strip().splitlines() or [p.stderr.strip()[-200:]])[-1]
    return p.returncode, last, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_sim.hil.track_ratio")
    ap.add_argument("--px4", required=True, metavar="DIR", help="PX4 SITL folder")
    ap.add_argument("mission", help="mission YAML")
    ap.add_argument("--runs", type=int, default=4, metavar="N")
    ap.add_argument("--instance", type=int, default=8, metavar="N")
    ap.add_argument("--sensors", choices=sorted(SENSOR_VARIANTS), default="default")
    ap.add_argument("--seed", type=int, default=0, metavar="S",
                    help="run k draws the HIL sensor noise with seed S + k (default 0)")
    ap.add_argument("--out", metavar="DIR", help="run folders (default: a new temporary folder)")
    ap.add_argument("--truth", action="store_true",
                    help="also write the HIL side's truth, one row per 4 ms step, to each run's truth.csv")
    args = ap.parse_args(argv)
    mission = Path(args.mission).resolve()
    if not mission.is_file():
        print(f"track_ratio: {args.mission}: no such mission file", file=sys.stderr)
        return 2
    from sitl_sim.hil.px4_process import Px4NotFound, find_px4_dir

    try:
        find_px4_dir(args.px4)
    except Px4NotFound as exc:
        print(f"track_ratio: --px4: {exc}", file=sys.stderr)
        return 2
    if not 0 <= args.instance <= 9 or args.runs < 1:
        print("track_ratio: --instance must be 0..9 and --runs >= 1", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="track_ratio_"))
    ref = _standin(mission, out / "standin")
    print(_line(f"{mission.name} stand-in", ref, None), flush=True)
    code = 0
    for k in range(args.runs):
        run_dir = out / f"px4_{args.sensors}_{k}"
        try:
            rc, last, wall = _px4_flight(args.px4, args.instance, mission, SENSOR_VARIANTS[args.sensors],
                                         run_dir, args.seed + k, truth=args.truth)
        except (TimeoutError, RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
            print(f"{mission.name} PX4 run {k}: {exc}", flush=True)
            code = 1
            continue
        figures = track_figures(run_dir) if (run_dir / "summary.json").is_file() else None
        if figures is None or rc != 0:
            print(f"{mission.name} PX4 run {k} ({args.sensors}): exit {rc}: {last}", flush=True)
            continue
        print(_line(f"{mission.name} PX4 run {k} ({args.sensors}, seed {args.seed + k})", figures, ref,
                    f", wall {wall:.1f} s"),
              flush=True)
    print(f"run folders: {out}")
    return code


if __name__ == "__main__":
    sys.exit(main())
