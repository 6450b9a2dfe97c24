"""`companion simulate MISSION.yaml`: fly a mission offline (physics + controller + mode machine).

    companion simulate MISSION.yaml [--controller dq|geometric] [--out DIR] [--seed N]
                       [--attitude-path inner_loop|torque] [--no-plots]

Precedence: defaults → the mission file → these flags (companion.mission.load.apply_overrides:
--controller → controller.type, --attitude-path → sim.attitude_path, --seed → sim.seed); a bad
flag is one line `companion simulate: <command line>: --flag: what is wrong`, exit 2.
Writes run.csv, summary.json and the figures to DIR (default runs/simulate-<mission>-<controller>/),
prints the mode transitions with their times and the key metrics. Exit 0 if the mission
completed, 1 if not, 2 for bad input (one line on stderr), 130 on Ctrl-C or SIGTERM (the log is
closed and summary.json says completed: false, reason "interrupted").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from companion.commands._common import integer_or_text as _integer
from companion.commands._common import load_mission_with_overrides


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", metavar="MISSION.yaml", help="mission file (config/missions/...)")
    parser.add_argument("--controller", metavar="dq|geometric", default=None,
                        help="controller family (default: the mission's)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default runs/simulate-<mission>-<controller>/)")
    parser.add_argument("--seed", type=_integer, default=None, metavar="N",
                        help="seed of every random draw (default: the mission's sim.seed)")
    parser.add_argument("--attitude-path", metavar="inner_loop|torque", default=None,
                        help="inner_loop: attitude+thrust into the PX4-like inner loop (as in flight); "
                             "torque: the paper's torque-level law (default: the mission's "
                             "sim.attitude_path)")
    parser.add_argument("--no-plots", action="store_true", help="do not draw the PNG figures")


def _fmt(x: Any, unit: str = "", nd: int = 3) -> str:
    if x is None:
        return "n/a"
    return f"{x:.{nd}f}{unit}"


def print_summary(summary: dict[str, Any], out_dir: Path | None) -> None:
    for p in summary.get("phases", []):
        print(f"  {p['start_s']:7.2f} s  {p['mode']:<8} ({_fmt(p['end_s'] - p['start_s'], ' s', 2)})"
              f"  -> {p['reason']}")
    tr = summary.get("track", {})
    print(f"setup {_fmt(summary.get('setup_time_s'), ' s', 2)}, "
          f"pull {_fmt(summary.get('pull_time_s'), ' s', 2)}, "
          f"lift {_fmt(summary.get('lift_time_s'), ' s', 2)}")
    print(f"track: load position error max {_fmt(tr.get('load_pos_err_max_m'), ' m', 4)}, "
          f"rms {_fmt(tr.get('load_pos_err_rms_m'), ' m', 4)}; cable direction error max "
          f"{_fmt(tr.get('cable_dir_err_max_deg'), ' deg', 2)}; "
          f"swing max {_fmt(tr.get('swing_angle_max_deg'), ' deg', 2)}")
    rtf = summary.get("real_time_factor")
    print(f"{'completed' if summary.get('completed') else 'NOT completed'}: {summary.get('reason')}"
          f" (sim {_fmt(summary.get('sim_time_s'), ' s', 1)}, {_fmt(rtf, 'x real time', 0)})")
    if out_dir is not None:
        print(f"run log: {out_dir}")


def run(args: argparse.Namespace) -> int:
    from companion.errors import CargoDqError
    from companion.offline.simulate import simulate

    mission = load_mission_with_overrides("simulate", args.mission, controller=args.controller,
                                          attitude_path=args.attitude_path, seed=args.seed)
    if mission is None:
        return 2
    controller = mission.controller.type
    name = getattr(mission, "name", None) or Path(args.mission).stem
    out_dir = Path(args.out) if args.out else Path("runs") / f"simulate-{name}-{controller}"
    import signal

    # Ctrl-C / SIGTERM: stop at the next control step (log closed, summary "interrupted"); a
    # second signal interrupts at once (the log is still closed by simulate's finally)
    stop: dict[str, str | None] = {"reason": None}

    def _stop(signum: int, frame: Any) -> None:
        if stop["reason"] is not None:
            raise KeyboardInterrupt
        stop["reason"] = "interrupted"

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = simulate(mission, controller, seed=mission.sim.seed, attitude_path=mission.sim.attitude_path,
                          out_dir=out_dir, plots=not args.no_plots, stop_request=lambda: stop["reason"])
    except CargoDqError:
        raise  # bad input: companion.cli prints its one line
    except KeyboardInterrupt:
        print(f"companion simulate: interrupted; partial log in {out_dir}", file=sys.stderr)
        return 130
    except Exception as exc:
        print(f"companion simulate: simulation failed: {type(exc).__name__}: {exc} "
              f"(partial log in {out_dir})", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    path = result.summary.get("attitude_path")
    print(f"mission {name}, controller {controller}, attitude path {path}, seed {result.summary.get('seed')}")
    print_summary(result.summary, out_dir)
    if stop["reason"] is not None:
        print(f"companion simulate: interrupted; log closed in {out_dir}", file=sys.stderr)
        return 130
    return 0 if result.completed else 1
