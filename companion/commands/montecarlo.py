"""`companion montecarlo MISSION.yaml`: the paper's Sim 2 robustness study.

    companion montecarlo MISSION.yaml [--runs 100] [--controllers dq,geometric] [--seed N]
                         [--workers K | --scheduler tcp://HOST:8786 | --scheduler local:N]
                         [--resume] [--sweep KEY=V1,V2,...]... [--out DIR] [--snr-db DB]
                         [--attitude-path torque|inner_loop] [--physics-dt S] [--no-plots]
                         [--no-progress]

Precedence: defaults → the mission file → these flags. --attitude-path and --seed go through
companion.mission.load.apply_overrides (a bad value is one line `companion montecarlo: <command
line>: --flag: ...`, exit 2); without --attitude-path the study uses the torque path, the paper's
Sim 2 setting, not the mission's sim.attitude_path; without --seed, the mission's sim.seed.
Each run perturbs the plant's m_v, m_l, l, J_v at the given SNR and disturbs the UAV's force and
torque; every controller flies the same draws (see companion.offline.montecarlo). Writes
DIR/montecarlo.json (default runs/montecarlo-<mission>/) and the figures, streams every finished
run to DIR/runs.jsonl (--resume picks up from it); prints per-controller statistics and the
paired comparison. --scheduler runs on Dask (the `cluster` extra; docs/montecarlo.md). --sweep
(repeatable) runs the study at every point of the grid, in DIR/point-KK/, plus DIR/sweep.json
with each point compared to the first on the same draws. A progress bar (runs done, rate, ETA)
goes to stderr. Exit 0 when every run of every controller completed, 1 otherwise, 2 for bad
input, 130 when interrupted (the finished runs are kept).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from companion.commands._common import integer_or_text as _integer
from companion.commands._common import load_mission_with_overrides
from companion.commands.argtypes import positive_integer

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


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", metavar="MISSION.yaml", help="mission file (config/missions/...)")
    parser.add_argument("--runs", type=positive_integer, default=100, help="number of runs (default 100)")
    parser.add_argument("--controllers", type=_controllers, default=["dq", "geometric"],
                        help="comma-separated controller families (default dq,geometric)")
    parser.add_argument("--seed", type=_integer, default=None, metavar="N",
                        help="seed of every draw (default: the mission's sim.seed)")
    parser.add_argument("--workers", type=positive_integer, default=min(2, os.cpu_count() or 1),
                        help="worker processes of the local pool (default min(2, cores))")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT|local:N", default=None,
                        help="run on Dask: an existing scheduler, or a LocalCluster of N single-threaded "
                             "workers (needs the cargo-dq[cluster] extra)")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the finished runs in DIR/runs.jsonl (the same study) and run the rest")
    parser.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="sweep a mission value over a grid, e.g. controller.dq.k_pl.real[2]=20,30 "
                             "(repeatable: the grid is the product)")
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


def print_report(res: dict[str, Any], out_dir: Path, title: str = "Monte Carlo") -> None:
    print(f"{title}: mission {res['mission']}, {res['runs']} runs x "
          f"{len(res['controllers'])} controllers, "
          f"seed {res['seed']}, SNR {res['snr_db']:g} dB, {res['engine']}, "
          f"{res['wall_time_s']:.1f} s wall"
          + (f" ({res['runs_restored']} runs resumed from disk)" if res.get("runs_restored") else ""))
    for c in res["controllers"]:
        p = res["per_controller"][c]
        l2 = p["l2_err_m_s05"]
        print(f"  {c:<10} completed {p['completed']}/{p['runs']}; L2 error mean {_f(l2['mean'])} "
              f"(sd {_f(l2['std'])}) m·s^0.5; max error mean {_f(p['err_max_m']['mean'])} m; "
              f"load RMS jerk mean {_f(p['load_rms_jerk_m_s3']['mean'])} m/s³")
    for cmp in res["paired"]:
        if cmp["metric"] not in ("l2_err_m_s05", "load_rms_jerk_m_s3"):
            continue
        print(f"  paired {cmp['metric']} ({cmp['diff']}): {_paired_text(cmp)}")
    if res.get("plots_skipped"):
        print(f"  figures skipped: {res['plots_skipped']}")
    print(f"results: {out_dir}")


def _paired_text(cmp: dict[str, Any]) -> str:
    keys = [k for k in cmp if k.endswith("_better")]
    wins = ", ".join(f"{k.removesuffix('_better')} better in {cmp[k]}" for k in keys)
    ci = cmp["ci95_mean_diff"]
    ci_txt = f"[{_f(ci[0])}, {_f(ci[1])}]" if ci else "n/a"
    return f"{wins}; mean diff {_f(cmp['mean_diff'])}, 95% bootstrap CI {ci_txt}"


def print_sweep(sw: dict[str, Any], out_dir: Path) -> None:
    for pt, res in zip(sw["points"], sw["results"]):
        print_report(res, out_dir / str(pt["dir"]), title=f"sweep point p{pt['index']} ({pt['label']})")
    for cmp in sw["paired_across_points"]:
        if cmp["metric"] != "l2_err_m_s05":
            continue
        print(f"  across points, {cmp['controller']} {cmp['metric']} ({cmp['diff']}; p0 = {cmp['baseline']}, "
              f"{cmp['diff'].split(' - ')[1]} = {cmp['point']}): {_paired_text(cmp)}")
    print(f"sweep: {out_dir / 'sweep.json'}")


class _Bar:
    """The progress bar on stderr (rich): runs done of total, rate, elapsed and ETA. Created at the
    first report, so runs restored by --resume count as done without inflating the rate."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self._progress: Any = None
        self._task: Any = None

    def __call__(self, done: int, total: int) -> None:
        if self._progress is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                                      TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True))
            self._progress.start()
            self._task = self._progress.add_task(self.desc, total=total, completed=done, rate="")
            return
        self._progress.update(self._task, completed=done, total=total)
        speed = self._progress.tasks[0].speed
        self._progress.update(self._task, rate=f"{speed:.2f} runs/s" if speed else "")

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


def run(args: argparse.Namespace) -> int:
    from companion.errors import CargoDqError
    from companion.mission.load import MissionError
    from companion.offline.closed_loop import SimulationError
    from companion.offline.montecarlo import (
        MC_ATTITUDE_PATH,
        MONTECARLO_JSON,
        RUNS_JSONL,
        make_engine,
        montecarlo,
        parse_sweep,
        sweep_study,
    )

    mission = load_mission_with_overrides("montecarlo", args.mission, attitude_path=args.attitude_path,
                                          seed=args.seed)
    if mission is None:
        return 2
    # the study's own default path is the paper's torque level (companion.offline.montecarlo)
    attitude_path = mission.sim.attitude_path if args.attitude_path is not None else MC_ATTITUDE_PATH
    name = getattr(mission, "name", None) or Path(args.mission).stem
    out_dir = Path(args.out) if args.out else Path("runs") / f"montecarlo-{name}"
    bars: list[_Bar] = []

    def bar(desc: str) -> _Bar | None:
        if args.no_progress:
            return None
        bars.append(_Bar(desc))
        return bars[-1]

    study_kw: dict[str, Any] = dict(runs=args.runs, controllers=args.controllers, seed=mission.sim.seed,
                                    snr_db=args.snr_db, attitude_path=attitude_path,
                                    physics_dt_s=args.physics_dt, plots=not args.no_plots, resume=args.resume)
    try:
        axes = [parse_sweep(text) for text in args.sweep]
        with make_engine(args.workers, args.scheduler) as engine:
            if axes:
                sw = sweep_study(mission, axes, out_dir, engine=engine,
                                 point_progress=lambda k, label: bar(f"p{k} {label}"), **study_kw)
            else:
                res = montecarlo(mission, out_dir=out_dir, engine=engine, progress=bar("montecarlo"),
                                 **study_kw)
    except (SimulationError, ValueError, CargoDqError, MissionError) as exc:
        print(f"companion montecarlo: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        saved = (out_dir / MONTECARLO_JSON).exists() or any(out_dir.glob(f"**/{RUNS_JSONL}"))
        where = f"; the finished runs are in {out_dir} (rerun with --resume)" if saved else ""
        print(f"companion montecarlo: interrupted{where}", file=sys.stderr)
        return 130
    finally:
        for b in bars:
            b.close()
    if axes:
        print_sweep(sw, out_dir)
        results = sw["results"]
    else:
        print_report(res, out_dir)
        results = [res]
    ok = all(r["per_controller"][c]["completed"] == r["runs"] for r in results for c in r["controllers"])
    return 0 if ok else 1
