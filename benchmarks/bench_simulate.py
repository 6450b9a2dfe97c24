"""Real-time factor of the offline closed loop and wall time of the Monte Carlo study.

    python benchmarks/bench_simulate.py [--mission config/missions/paper_sim1.yaml]
                                        [--mc-runs 100] [--workers 2] [--skip-mc]
                                        [--no-breakdown] [--repeat 3] [--dask-runs N]

Figures, all measured in the same run (these machines are shared and noisy, so each is also
given as a ratio against a baseline measured right beside it):

1. baseline: the physics alone (plant + PX4-like inner loop, or plant alone for the torque path)
   held at a hover setpoint for the same simulated time as the mission — what the closed loop
   can never beat;
2. `simulate(mission)` (no files, no plots) on the inner-loop path and on the torque path:
   real-time factor = simulated time / wall time, and its ratio to the physics-alone factor;
   then with the run log written (what `companion simulate --no-plots` does);
3. `montecarlo(mission, runs, ("dq", "geometric"), workers)` wall time (target ≤ 10 s for
   100 runs × 2 controllers on 2 cores) in its default setup (torque path, the mission's
   physics step, stopped after Track, Track rows only), and its ratio to runs × (one nominal
   run of each controller in that setup) / workers, the ideal parallel time;
4. where the time of one closed-loop run goes (off with `--no-breakdown`): the Python loop of
   `run_loop` (every step in Python: what runs outside the compiled spans of
   companion.offline.span — Setup, Pull, each move's end, any run with noise or a disturbance)
   taken apart (measurement, mode machine with its controller, the controller alone,
   the MAVLink boundary, the run-log row, the physics) with a clock around each part, as shares
   of the loop (the clock calls add a little to every part; the shares are what to compare);
5. with `--dask-runs N`: the same study of N runs × 2 controllers on the process pool and on a
   2-worker Dask LocalCluster, back to back, each engine started and warmed by a 2-run study first
   (its start and warm-up given beside it): the study walls, each engine's use of its workers
   (Σ per-run wall / workers / study wall: robust to the machine's load, which back-to-back walls
   are not), and whether the per-run metrics of the two `runs.jsonl` are identical.

At the end the figures are printed as one markdown table. With `--before REF` (a commit, e.g.
f610e7e) the harness runs itself on that tree (`git archive REF` into a temporary folder, this
venv) and on this one, alternately, `--rounds` times each in fresh processes, and the table has a
column for each with their ratio (the best round of each side: the least disturbed by the
machine's other jobs). The Monte Carlo rows also give the CPU time of the study (this process and
its workers) over the CPU time of the same number of nominal runs: unlike the wall, that ratio
does not move with the machine's load.

Everything is warmed up first (the plant's numba kernels compile on first use); each single-run
figure is the best of `--repeat` (default 3) runs, the least disturbed by the machine's other jobs,
timed in CPU seconds of the process (`time.process_time`: one thread, so on a shared machine
it is the run's own cost; a wall clock adds whatever the other jobs took). The Monte Carlo wall
is a wall (that is its point); its CPU ratio is the load-independent figure.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"
T = TypeVar("T")


def _best(n: int, run: Callable[[], T]) -> tuple[T, float]:
    """The result and the least time of `n` calls, in CPU seconds of this process (a single run
    is one thread: on a shared machine its CPU time moves far less with the load than its wall)."""
    best: tuple[T, float] | None = None
    for _ in range(max(1, n)):
        t0 = time.process_time()
        r = run()
        wall = time.process_time() - t0
        if best is None or wall < best[1]:
            best = (r, wall)
    assert best is not None
    return best


def _physics_alone(mission, sim_time_s: float, path: str) -> float:
    """CPU time of `sim_time_s` of plant (+ inner loop) at a fixed hover setpoint."""
    from sitl_sim.plant.inner_loop import InnerLoopSim, ThrustCurve
    from sitl_sim.plant.physics import Plant

    vp = mission.vehicle
    plant = Plant(vp, mission.sim.dt_s)
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 1.0 + vp.cable_length_m), load_pos_enu_m=(0.0, 0.0, 1.0))
    control_dt = 1.0 / mission.sim.control_rate_hz
    n = round(sim_time_s / control_dt)
    hover_n = vp.m_total_kg * vp.g_m_s2
    steps = round(control_dt / plant.dt_s)
    t0 = time.process_time()
    if path == "torque":
        for _ in range(n):
            plant.step_wrench(hover_n, (0.0, 0.0, 0.0), steps)
    else:
        inner = InnerLoopSim(plant)
        u = ThrustCurve(vp).newton_to_norm(hover_n)
        for _ in range(n):
            inner.step_attitude((1.0, 0.0, 0.0, 0.0), u, control_dt)
    return time.process_time() - t0


def _offline_api():
    """(build_closed_loop, cargo_state_from_kinematics, run_generators, make_row_fn) from the tree
    being measured: this tree's modules, or the one module each lived in before (main f610e7e),
    so that `--before REF` runs this very harness on an older tree. make_row_fn(g_m_s2) gives
    what the loop calls per step for its row: the columns' append where rows are columns, the
    dict of make_row before."""
    try:
        from companion.logs.columns import RunColumns
        from companion.offline.closed_loop import build_closed_loop, run_generators
        from companion.offline.measure import cargo_state_from_kinematics

        def make_row_fn(g_m_s2):
            return RunColumns(g_m_s2=g_m_s2).append
    except ImportError:
        try:
            from companion.logs.rows import make_row
            from companion.offline.closed_loop import build_closed_loop, run_generators
            from companion.offline.measure import cargo_state_from_kinematics
        except ImportError:
            from companion.logs.runlog import make_row
            from companion.offline.simulate import (
                build_closed_loop,
                cargo_state_from_kinematics,
                run_generators,
            )

        def make_row_fn(g_m_s2):
            return lambda t, mode, s, ref, cmd: make_row(t, mode, s, ref, cmd, g_m_s2=g_m_s2)
    return build_closed_loop, cargo_state_from_kinematics, run_generators, make_row_fn


def _breakdown(mission, path: str) -> dict[str, float]:
    """Seconds spent in each part of one nominal dq run (see the module docstring, item 4)."""
    build_closed_loop, cargo_state_from_kinematics, run_generators, make_row_fn = _offline_api()

    built = build_closed_loop(mission, controller="dq", plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path=path)
    stepper, plant, act = built.stepper, built.plant, built.actuator
    row = make_row_fn(built.g_m_s2)
    machine = stepper.machine
    pc = time.perf_counter
    ctrl_s = [0.0]
    for c in {id(c): c for c in (machine.controllers.pose, machine.controllers.load)}.values():
        update = c.update

        def timed(state, ref, _update=update):
            t0 = pc()
            out = _update(state, ref)
            ctrl_s[0] += pc() - t0
            return out

        c.update = timed
    machine_s = [0.0]
    machine_step = machine.step

    def timed_machine(state, _step=machine_step):
        t0 = pc()
        out = _step(state)
        machine_s[0] += pc() - t0
        return out

    machine.step = timed_machine
    parts = dict.fromkeys(("measurement", "mode machine", "boundary", "row", "physics"), 0.0)
    n_max = round(built.max_time_s / built.control_dt_s)
    for _ in range(n_max):
        t0 = pc()
        s = cargo_state_from_kinematics(plant.kinematics)
        t1 = pc()
        m0 = machine_s[0]
        out = stepper.step(s)  # the mode machine (timed inside) + the boundary
        ms = out.mode_step
        t3 = pc()
        row(s.t_s, ms.mode, s, ms.reference, ms.command)
        t4 = pc()
        if ms.done:
            break
        act.apply(out, built.control_dt_s)
        t5 = pc()
        dm = machine_s[0] - m0
        parts["measurement"] += t1 - t0
        parts["mode machine"] += dm
        parts["boundary"] += (t3 - t1) - dm
        parts["row"] += t4 - t3
        parts["physics"] += t5 - t4
    parts["controller (in the mode machine)"] = ctrl_s[0]
    return parts


def _dask_vs_pool(mission, runs: int, workers: int) -> None:
    """Item 5 of the module docstring."""
    import importlib.util
    import json
    import tempfile

    from companion.offline.montecarlo import RUNS_JSONL, montecarlo
    from companion.offline.montecarlo.study import make_engine

    if importlib.util.find_spec("distributed") is None:
        print("dask vs pool: skipped (Dask distributed not installed: pip install -e '.[cluster]')")
        return
    per_run: dict[str, list[dict]] = {}
    walls: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in (("pool", {"workers": workers}), ("dask", {"scheduler": f"local:{workers}"})):
            t0 = time.perf_counter()
            with make_engine(**kw) as eng:
                t1 = time.perf_counter()
                # both engines warm before the timed study: the pool's parent and the Dask workers
                # load the kernels here (a 2-run study), so the study walls compare the engines
                # running, and each one's start + warm-up is given beside it
                montecarlo(mission, runs=2, controllers=("dq", "geometric"), seed=2,
                           out_dir=Path(tmp) / f"{name}-warm", plots=False, engine=eng)
                t2 = time.perf_counter()
                montecarlo(mission, runs=runs, controllers=("dq", "geometric"), seed=1,
                           out_dir=Path(tmp) / name, plots=False, engine=eng)
                wall = time.perf_counter() - t2
            lines = (Path(tmp) / name / RUNS_JSONL).read_text().splitlines()
            rows = sorted((r for r in map(json.loads, lines) if "run" in r), key=lambda r: r["run"])
            busy = sum(r[c]["wall_s"] for r in rows for c in ("dq", "geometric"))
            per_run[name] = [{k: ({kk: vv for kk, vv in v.items() if kk != "wall_s"} if isinstance(v, dict)
                                  else v) for k, v in r.items()} for r in rows]
            print(f"{name:<4} {runs} runs x 2, {workers} workers: study {wall:.2f} s wall (engine start "
                  f"{t1 - t0:.2f} s, then a warm-up study of 2 runs {t2 - t1:.2f} s); workers busy "
                  f"{busy / workers / wall:.2f} of the wall")
            walls[name] = wall
    same = per_run["pool"] == per_run["dask"]
    print(f"dask vs pool: study wall {walls['dask'] / walls['pool']:.2f}x the pool's; per-run metrics "
          f"identical for all {len(per_run['pool'])} runs: {same}")


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished (joined) child processes."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _measure(args: argparse.Namespace) -> dict[str, float]:
    """Every figure of the module docstring (items 1-4), printed as it is measured."""
    from companion.mission.load import load_mission
    from companion.offline.montecarlo import montecarlo
    from companion.offline.simulate import simulate

    fig: dict[str, float] = {}
    mission = load_mission(args.mission)
    print(f"mission {mission.name}: physics dt {mission.sim.dt_s:g} s, "
          f"control {mission.sim.control_rate_hz:g} Hz, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    single: dict[str, float] = {}
    for path in ("inner_loop", "torque"):
        # warm-up: a whole flight (numba kernels load on first use, the summary's among them, and
        # a process's first flight pays the interpreter's and the caches' first pass, ~40 %)
        simulate(mission, "dq", seed=0, attitude_path=path, out_dir=None)
        _physics_alone(mission, 0.5, path)
        res, wall = _best(args.repeat, lambda path=path: simulate(mission, "dq", seed=0, attitude_path=path,
                                                                   out_dir=None))
        sim_t = res.summary["sim_time_s"] or 0.0
        base = min(_physics_alone(mission, sim_t, path) for _ in range(args.repeat))
        rtf, rtf_base = sim_t / wall, sim_t / base
        single[path] = wall
        fig[f"simulate {path}, x real time"] = rtf
        fig[f"physics alone {path}, x real time"] = rtf_base
        fig[f"closed loop / physics alone, {path}"] = rtf / rtf_base
        print(f"simulate dq {path:<10}: {sim_t:5.1f} s simulated in {wall:6.3f} s = {rtf:6.1f}x "
              f"real time (completed={res.completed}); physics alone {rtf_base:6.1f}x; "
              f"closed loop / physics alone = {rtf / rtf_base:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        res, wall = _best(args.repeat, lambda: simulate(mission, "dq", seed=0, out_dir=Path(tmp) / "run",
                                                        plots=False))
        sim_t = res.summary["sim_time_s"] or 0.0
        ratio = single[mission.sim.attitude_path] / wall
        fig[f"simulate {mission.sim.attitude_path} with run log, x real time"] = sim_t / wall
        fig["with / without run log"] = ratio
        print(f"simulate dq {mission.sim.attitude_path} with run log (run.csv + summary.json, no plots): "
              f"{sim_t / wall:6.1f}x real time; with / without log = {ratio:.2f}")
    if not args.no_breakdown:
        for path in ("inner_loop", "torque"):
            parts = min((_breakdown(mission, path) for _ in range(args.repeat)),
                        key=lambda p: sum(v for k, v in p.items() if not k.startswith("controller")))
            loop = sum(v for k, v in parts.items() if not k.startswith("controller"))
            for k, v in parts.items():
                fig[f"share of the loop ({path}): {k}, %"] = 100 * v / loop
            print(f"where one dq run's Python loop goes ({path}, every step in Python, {loop:.3f} s, best of "
                  f"{args.repeat}): " + ", ".join(f"{k} {100 * v / loop:.0f} %" for k, v in parts.items()))
    if not args.skip_mc:
        from companion.offline.montecarlo import MC_ATTITUDE_PATH, MC_STOP_AFTER

        path = MC_ATTITUDE_PATH
        dt_mc = mission.sim.dt_s
        one, one_cpu = [], 0.0
        try:  # the rows a study keeps, as the tree's study asks for them
            from companion.offline.montecarlo.study import study_spec

            spec_kw = study_spec(mission, 1, ("dq",), 0, None, path, dt_mc, None).sim_kwargs
            given = ("physics_dt_s", "stop_after_mode", "stop_on_abort")
            kw = {k: v for k, v in spec_kw.items() if k not in given}
        except ImportError:
            from companion.offline.montecarlo import mc_row

            kw = {"row_fn": mc_row}
        for ctrl in ("dq", "geometric"):
            simulate(mission, ctrl, seed=0, attitude_path=path, physics_dt_s=dt_mc, max_time_s=0.5)
            c0 = _cpu_s()
            one.append(_best(args.repeat, lambda ctrl=ctrl: simulate(
                mission, ctrl, seed=0, attitude_path=path, physics_dt_s=dt_mc,
                stop_after_mode=MC_STOP_AFTER, stop_on_abort=True, **kw))[1])
            one_cpu += (_cpu_s() - c0) / max(1, args.repeat)
        print(f"one Monte Carlo run (torque path, dt {dt_mc:g} s, stop after {MC_STOP_AFTER}): "
              f"dq {one[0]:.3f} s, geometric {one[1]:.3f} s")
        c0 = _cpu_s()
        t0 = time.perf_counter()
        res = montecarlo(mission, runs=args.mc_runs, controllers=("dq", "geometric"), seed=1,
                         workers=args.workers, out_dir=None, plots=False)
        wall = time.perf_counter() - t0
        cpu = _cpu_s() - c0
        ideal = args.mc_runs * sum(one) / args.workers
        done = {c: res["per_controller"][c]["completed"] for c in res["controllers"]}
        fig[f"montecarlo {args.mc_runs} x 2, {args.workers} workers, wall s"] = wall
        runs_detail = res.get("runs_detail") or []
        vehicle_s = sum((r.get(c) or {}).get("sim_time_s") or 0.0
                        for r in runs_detail for c in ("dq", "geometric"))
        if vehicle_s:
            fig["montecarlo simulated vehicle-s per wall s"] = vehicle_s / wall
        fig["montecarlo wall / ideal (runs x one run / workers)"] = wall / ideal
        fig["montecarlo CPU / (runs x one run's CPU)"] = cpu / (args.mc_runs * one_cpu)
        print(f"montecarlo {args.mc_runs} runs x 2 controllers, {args.workers} workers, {path}: "
              f"{wall:.2f} s wall (target <= 10 s for 100 runs); ideal {ideal:.2f} s from one "
              f"nominal run per controller; ratio {wall / ideal:.2f}; CPU {cpu:.1f} s = "
              f"{cpu / (args.mc_runs * one_cpu):.2f} x runs x one run's CPU; completed {done}")
    if args.dask_runs > 0:
        _dask_vs_pool(mission, args.dask_runs, args.workers)
    return fig


_BETTER_LOW = ("wall s", "wall / ideal", "CPU /")  # figures where less is better


def _table(cols: dict[str, dict[str, float]]) -> str:
    """The figures as a markdown table: one column per tree (+ after / before for two)."""
    names = list(cols)
    keys = [k for k in next(iter(cols.values())) if all(k in c for c in cols.values())]
    head = "| figure | " + " | ".join(names) + (" | after / before |" if len(names) == 2 else " |")
    lines = [head, "|---" * (len(names) + 1 + (len(names) == 2)) + "|"]
    for k in keys:
        vals = [cols[n][k] for n in names]
        row = f"| {k} | " + " | ".join(f"{v:.3g}" for v in vals) + " |"
        if len(names) == 2:
            row += f" {vals[1] / vals[0]:.2f} |" if vals[0] else " |"
        lines.append(row)
    return "\n".join(lines)


def _run_tree(tree: Path, argv: list[str], out: Path) -> dict[str, float]:
    """This harness on `tree` in a fresh process (its own imports), figures read back as JSON."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv, "--json", str(out)],
                   cwd=tree, env=env, check=True, timeout=3600)
    figs: dict[str, float] = json.loads(out.read_text())
    return figs


def _before_after(args: argparse.Namespace, argv: list[str]) -> None:
    """Item `--before REF`: both trees, alternately, `--rounds` times; the best of each figure."""
    passthrough: list[str] = []
    it = iter(argv)
    for a in it:  # drop --before REF and --rounds N (either form), keep the rest as given
        if a in ("--before", "--rounds"):
            next(it, None)
        elif not a.startswith(("--before=", "--rounds=")):
            passthrough.append(a)
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        archive = subprocess.run(["git", "archive", args.before], cwd=REPO, check=True,
                                 capture_output=True, timeout=120).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tf:
            tf.extractall(before, filter="data")
        rounds: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
        for r in range(args.rounds):
            for name, tree in (("before", before), ("after", REPO)):
                print(f"\n--- {name} ({args.before if name == 'before' else 'this tree'}), round {r + 1}",
                      flush=True)
                rounds[name].append(_run_tree(tree, passthrough, Path(tmp) / f"{name}-{r}.json"))
    best: dict[str, dict[str, float]] = {}
    for name, runs in rounds.items():
        # each figure its best round; the shares of the loop all from the round of the fastest loop
        fastest = max(runs, key=lambda run: run.get("simulate inner_loop, x real time", 0.0))
        best[name] = {}
        for k in runs[0]:
            vals = [run[k] for run in runs if k in run]
            if k.startswith("share of the loop"):
                best[name][k] = fastest.get(k, vals[0])
            else:
                best[name][k] = min(vals) if any(s in k for s in _BETTER_LOW) else max(vals)
    print(f"\nbefore = {args.before}, after = this tree; best of {args.rounds} round(s) each, "
          f"load average now {os.getloadavg()[0]:.1f}:\n")
    print(_table({f"before ({args.before})": best["before"], "after": best["after"]}))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--mc-runs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--skip-mc", action="store_true")
    ap.add_argument("--no-breakdown", action="store_true")
    ap.add_argument("--dask-runs", type=int, default=0, help="also compare the pool with Dask local:2")
    ap.add_argument("--repeat", type=int, default=3, help="best of N for each single-run figure")
    ap.add_argument("--before", default=None, help="a git commit to measure beside this tree")
    ap.add_argument("--rounds", type=int, default=2, help="with --before: rounds of each tree")
    ap.add_argument("--json", default=None, help=argparse.SUPPRESS)  # the figures, for --before
    argv = list(argv if argv is not None else [])
    args = ap.parse_args(argv)
    if args.before:
        _before_after(args, argv)
        return 0
    fig = _measure(args)
    if args.json:
        Path(args.json).write_text(json.dumps(fig))
    else:
        print("\n" + _table({"this tree": fig}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
