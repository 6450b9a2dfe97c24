"""`companion montecarlo MISSION.yaml`: the paper's Sim 2 robustness study.

    companion montecarlo MISSION.yaml [--runs 100] [--controllers dq,geometric] [--seed N]
                         [--workers K] [--out DIR] [--snr-db DB] [--attitude-path torque|inner_loop]
                         [--physics-dt S] [--no-plots] [--no-progress]

Precedence: defaults → the mission file → these flags. --attitude-path and --seed go through
companion.mission.load.apply_overrides (a bad value is one line `companion montecarlo: <command
line>: --flag: ...`, exit 2); without --attitude-path the study uses the torque path, the paper's
Sim 2 setting, not the mission's sim.attitude_path; without --seed, the mission's sim.seed.
Each run perturbs the plant's m_v, m_l, l, J_v at the given SNR and disturbs the UAV's force and
torque; every controller flies the same draws (see companion.offline.montecarlo). Writes
DIR/montecarlo.json (default runs/montecarlo-<mission>/) and the figures; prints per-controller
statistics and the paired comparison. A progress bar goes to stderr. Exit 0 when every run of
every controller completed, 1 otherwise, 2 for bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from companion.commands._common import integer_or_text as _integer
from companion.commands._common import load_mission_with_overrides

KINDS = ("dq", "geometric")


def _controllers(text: str) -> list[str]:
    items = [c.strip() for c in text.split(",") if c.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list, e.g. dq,geometric")
    for c in items:
        if c not in KINDS:
            raise argparse.ArgumentTypeError(f"unknown controller {c!r} (expected {', '.join(KINDS)})")
    if len(set(items)) != len(items):
        raise argparse.ArgumentTypeError("a controller is listed twice")
    return items


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", metavar="MISSION.yaml", help="mission file (config/missions/...)")
    parser.add_argument("--runs", type=_positive_int, default=100, help="number of runs (default 100)")
    parser.add_argument("--controllers", type=_controllers, default=["dq", "geometric"],
                        help="comma-separated controller families (default dq,geometric)")
    parser.add_argument("--seed", type=_integer, default=None, metavar="N",
                        help="seed of every draw (default: the mission's sim.seed)")
    parser.add_argument("--workers", type=_positive_int, default=min(2, os.cpu_count() or 1),
                        help="worker processes (default min(2, cores))")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default runs/montecarlo-<mission>/)")
    parser.add_argument("--snr-db", type=float, default=None,
                        help="SNR of the plant parameter noise in dB "
                             "(default: the mission's montecarlo.snr_db)")
    parser.add_argument("--attitude-path", metavar="torque|inner_loop", default=None,
                        help="as for simulate (default torque: the paper's torque-level law, fast)")
    parser.add_argument("--physics-dt", type=float, default=None, metavar="S",
                        help="physics step in s (default: the mission's sim.dt_s)")
    parser.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _f(x: Any, nd: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{nd}g}"


def print_report(res: dict[str, Any], out_dir: Path) -> None:
    print(f"Monte Carlo: mission {res['mission']}, {res['runs']} runs x "
          f"{len(res['controllers'])} controllers, "
          f"seed {res['seed']}, SNR {res['snr_db']:g} dB, {res['workers']} workers, "
          f"{res['wall_time_s']:.1f} s wall")
    for c in res["controllers"]:
        p = res["per_controller"][c]
        l2 = p["l2_err_m_s05"]
        print(f"  {c:<10} completed {p['completed']}/{p['runs']}; L2 error mean {_f(l2['mean'])} "
              f"(sd {_f(l2['std'])}) m·s^0.5; max error mean {_f(p['err_max_m']['mean'])} m; "
              f"load RMS jerk mean {_f(p['load_rms_jerk_m_s3']['mean'])} m/s³")
    for cmp in res["paired"]:
        if cmp["metric"] not in ("l2_err_m_s05", "load_rms_jerk_m_s3"):
            continue
        keys = [k for k in cmp if k.endswith("_better")]
        wins = ", ".join(f"{k.removesuffix('_better')} better in {cmp[k]}" for k in keys)
        ci = cmp["ci95_mean_diff"]
        ci_txt = f"[{_f(ci[0])}, {_f(ci[1])}]" if ci else "n/a"
        print(f"  paired {cmp['metric']} ({cmp['diff']}): {wins}; mean diff {_f(cmp['mean_diff'])}, "
              f"95% bootstrap CI {ci_txt}")
    print(f"results: {out_dir}")


def run(args: argparse.Namespace) -> int:
    from companion.offline.montecarlo import MC_ATTITUDE_PATH, MONTECARLO_JSON, montecarlo
    from companion.offline.simulate import SimulationError

    mission = load_mission_with_overrides("montecarlo", args.mission, attitude_path=args.attitude_path,
                                          seed=args.seed)
    if mission is None:
        return 2
    # the study's own default path is the paper's torque level (companion.offline.montecarlo)
    attitude_path = mission.sim.attitude_path if args.attitude_path is not None else MC_ATTITUDE_PATH
    name = getattr(mission, "name", None) or Path(args.mission).stem
    out_dir = Path(args.out) if args.out else Path("runs") / f"montecarlo-{name}"
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.runs, desc="montecarlo", unit="run", file=sys.stderr)
    try:
        res = montecarlo(mission, runs=args.runs, controllers=args.controllers, seed=mission.sim.seed,
                         workers=args.workers, out_dir=out_dir, snr_db=args.snr_db,
                         attitude_path=attitude_path, physics_dt_s=args.physics_dt,
                         plots=not args.no_plots,
                         progress=bar.update if bar is not None else None)
    except (SimulationError, ValueError) as exc:
        print(f"companion montecarlo: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        saved = out_dir / MONTECARLO_JSON
        where = f"; the finished runs are in {saved}" if saved.exists() else ""
        print(f"companion montecarlo: interrupted{where}", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    print_report(res, out_dir)
    ok = all(res["per_controller"][c]["completed"] == res["runs"] for c in res["controllers"])
    return 0 if ok else 1
