"""Peers: our closed loop and Monte Carlo beside rotorpy (PyPI), in one run on the same machine.

Figures, each a ratio within this run (the machine is shared, absolute times drift):
- our `simulate` (dq, cable + load, physics at the mission's step, control 100 Hz): real-time
  factor (simulated s / wall s);
- rotorpy's single-vehicle closed loop (Multirotor + SE3Control with rotorpy's defaults: aero on,
  its default integrator, default IMU/mocap; a circle, no cable, no wind;
  its controller runs every simulator step): real-time factor at 100 Hz and at 1 kHz;
- study throughput, simulated vehicle-seconds per wall second: our Monte Carlo (N runs × 2
  controllers on the process pool; every run flies until Track ends) against rotorpy's
  single-vehicle loop (one process) and, where torch is installed, its batched simulator
  (BatchedMultirotor, RK4) — without torch that line is skipped with the reason.

rotorpy is not a dependency. Its figures come from `--rotorpy-python PY` (default: this
interpreter), a Python with rotorpy (and, for the batched simulator, torch + roma + torchdiffeq)
in its own venv, run as a subprocess of this script in the same run:

    python3 -m venv /tmp/peers && /tmp/peers/bin/pip install torch==2.13.0 rotorpy roma torchdiffeq
    python benchmarks/bench_peers.py --mc-runs 100 --workers 2 --rotorpy-python /tmp/peers/bin/python

(`torch==2.13.0` is the CPU build this machine's pip takes from disk; a plain `torch` would pull
a CUDA build of several GB.) The batched simulator runs `--batch` vehicles (default 1,000) for
`--batch-s` simulated seconds with its SE3 controller at 100 Hz, RK4, on as many torch threads as
our study has workers (the same cores) and on one
(the better of the two is the peer's figure); then once more at our steps, the matched comparison:
its RK4 at 1 kHz with its controller held at 100 Hz, as ours runs (for a quarter of `--batch-s`:
ten times the steps a simulated second). Without rotorpy the lines say why they are skipped.

    python -m benchmarks peers
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"
ROTORPY_FLIGHT_S = 10.0


def _ours_single(mission: Any) -> float:
    from companion.offline.simulate import simulate

    # warm: a whole flight first (its first one also loads the summary's kernel and pays the
    # interpreter's and the caches' first pass, ~40 % of one run), then the best of three
    simulate(mission, "dq", seed=0, out_dir=None)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate(mission, "dq", seed=0, out_dir=None)
        best = min(best, time.perf_counter() - t0)
    return float(res.summary["sim_time_s"] or 0.0) / best


def _ours_study(mission: Any, runs: int, workers: int) -> tuple[float, float, float]:
    """(simulated vehicle-seconds, wall s, vehicle-s per wall s) of a Monte Carlo study."""
    from companion.offline.montecarlo import montecarlo

    t0 = time.perf_counter()
    res = montecarlo(mission, runs=runs, controllers=("dq", "geometric"), seed=1, workers=workers,
                     out_dir=None, plots=False)
    wall = time.perf_counter() - t0
    sim_s = sum(float(r[c].get("sim_time_s") or 0.0) for r in res["runs_detail"] for c in res["controllers"])
    return sim_s, wall, sim_s / wall


def _rotorpy_single(rate_hz: float) -> float:
    """Real-time factor of rotorpy's single-vehicle closed loop, ROTORPY_FLIGHT_S of flight."""
    import numpy as np
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    env = Environment(vehicle=Multirotor(quad_params), controller=SE3Control(quad_params),
                      trajectory=ThreeDCircularTraj(radius=np.array([1.0, 1.0, 0.0])), sim_rate=rate_hz)
    t0 = time.perf_counter()
    env.run(t_final=ROTORPY_FLIGHT_S, terminate=False, plot=False, animate_bool=False, verbose=False)
    return ROTORPY_FLIGHT_S / (time.perf_counter() - t0)


def _rotorpy_batched(n: int, flight_s: float, rate_hz: float, threads: int,
                     physics_hz: float | None = None) -> float:
    """Simulated vehicle-seconds per wall second of rotorpy's batched simulator (BatchedMultirotor,
    RK4, aero on; BatchedSE3Control at `rate_hz`; a circle per vehicle; no cable, no wind). The
    physics steps at `physics_hz` (default `rate_hz`: one RK4 step per control update, rotorpy's
    own way), the command held between control updates as ours is."""
    import numpy as np
    import torch
    from rotorpy.controllers.quadrotor_control import BatchedSE3Control
    from rotorpy.trajectories.circular_traj import BatchedThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams

    torch.set_num_threads(threads)
    dev = torch.device("cpu")
    params = BatchedMultirotorParams([quad_params] * n, n, dev)
    f64 = torch.double
    init = {"x": torch.zeros(n, 3, dtype=f64), "v": torch.zeros(n, 3, dtype=f64),
            "q": torch.tensor([0, 0, 0, 1], dtype=f64).repeat(n, 1), "w": torch.zeros(n, 3, dtype=f64),
            "wind": torch.zeros(n, 3, dtype=f64), "rotor_speeds": torch.full((n, 4), 1788.53, dtype=f64)}
    vehicle = BatchedMultirotor(params, n, init, dev, control_abstraction="cmd_motor_speeds", aero=True,
                                integrator="rk4")
    controller = BatchedSE3Control(params, n, dev)
    traj = BatchedThreeDCircularTraj([[0.0, 0.0, 0.0]] * n, [[1.0, 1.0, 0.0]] * n, [[0.2, 0.2, 0.2]] * n,
                                     [False] * n, device=dev)
    per_control = max(1, round((physics_hz or rate_hz) / rate_hz))  # physics steps a control period
    dt = 1.0 / (rate_hz * per_control)
    idxs = np.arange(n)
    state = {k: v.clone() for k, v in init.items()}
    t = 0.0
    control = controller.update(t, state, traj.update(t), idxs=idxs)
    t0 = time.perf_counter()
    for k in range(1, round(flight_s / dt) + 1):
        state = vehicle.step(state, control, dt, idxs=idxs)
        t += dt
        if k % per_control == 0:
            control = controller.update(t, state, traj.update(t), idxs=idxs)
    return n * flight_s / (time.perf_counter() - t0)


def _rotorpy_figures(args: argparse.Namespace) -> dict[str, object]:
    """rotorpy's figures in this interpreter (a dict with a `skipped` reason where one is missing)."""
    out: dict[str, object] = {}
    if importlib.util.find_spec("rotorpy") is None:
        return {"skipped": f"rotorpy is not installed for {sys.executable}"}
    out["single"] = {str(hz): _rotorpy_single(hz) for hz in (100.0, 1000.0)}
    missing = [m for m in ("torch", "roma", "torchdiffeq") if importlib.util.find_spec(m) is None]
    if missing:
        out["batched_skipped"] = f"the batched simulator needs {', '.join(missing)} (not installed)"
    else:
        # its best of 1 thread and as many threads as our workers (torch's OpenMP threads spin
        # badly on a shared, oversubscribed machine; the peer gets its better figure)
        out["batched"] = {str(k): _rotorpy_batched(args.batch, args.batch_s, 100.0, k)
                          for k in sorted({1, args.workers})}
        # the matched comparison: its physics at our step (1 kHz RK4), its controller at our 100 Hz
        # (shorter flight: ten times the steps a second)
        out["batched_1khz"] = {str(k): _rotorpy_batched(args.batch, args.batch_s / 4.0, 100.0, k, 1000.0)
                               for k in sorted({1, args.workers})}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--mc-runs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--rotorpy-python", default=sys.executable,
                    help="a Python with rotorpy (+ torch, roma, torchdiffeq for the batched simulator)")
    ap.add_argument("--batch", type=int, default=1000, help="vehicles in rotorpy's batched simulator")
    ap.add_argument("--batch-s", type=float, default=2.0, help="simulated seconds of the batched run")
    ap.add_argument("--rotorpy-only", action="store_true", help=argparse.SUPPRESS)  # the subprocess
    args = ap.parse_args(argv if argv is not None else [])
    if args.rotorpy_only:
        print(json.dumps(_rotorpy_figures(args)))
        return 0

    from companion.mission.load import load_mission

    mission = load_mission(args.mission)
    print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} cores")
    ours_rtf = _ours_single(mission)
    print(f"ours: simulate dq {mission.name} (cable + load, physics dt {mission.sim.dt_s:g} s, control "
          f"{mission.sim.control_rate_hz:g} Hz): {ours_rtf:7.1f}x real time")
    sim_s, wall, ours_tp = _ours_study(mission, args.mc_runs, args.workers)
    print(f"ours: Monte Carlo {args.mc_runs} runs x 2 controllers, {args.workers} workers: {sim_s:.0f} "
          f"vehicle-s simulated in {wall:.1f} s = {ours_tp:7.1f} vehicle-s per wall s")

    cmd = [args.rotorpy_python, str(Path(__file__).resolve()), "--rotorpy-only",
           "--workers", str(args.workers), "--batch", str(args.batch), "--batch-s", str(args.batch_s)]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env, cwd=REPO)
        rp = json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else {
            "skipped": f"{args.rotorpy_python} failed: {proc.stderr.strip().splitlines()[-1:]}"}
    except (OSError, subprocess.TimeoutExpired, ValueError, IndexError) as exc:
        rp = {"skipped": f"{args.rotorpy_python}: {type(exc).__name__}: {exc}"}
    if "skipped" in rp:
        print(f"rotorpy: skipped ({rp['skipped']}; see the module docstring for its venv)")
        return 0
    single = {float(k): float(v) for k, v in rp["single"].items()}
    for hz, v in single.items():
        print(f"rotorpy: single vehicle, controller every step at {hz:g} Hz: {v:7.2f}x real time; "
              f"ours / rotorpy = {ours_rtf / v:.1f}")
    print(f"rotorpy: single vehicle at 100 Hz, one process: {single[100.0]:7.2f} vehicle-s per wall s; "
          f"our study / that = {ours_tp / single[100.0]:.1f} (ours has {args.workers} workers)")
    if "batched" in rp:
        for threads, b in rp["batched"].items():
            print(f"rotorpy: batched simulator, {args.batch} vehicles, RK4, SE3 control at 100 Hz, "
                  f"{threads} torch thread(s): {float(b):7.1f} vehicle-s per wall s; "
                  f"our study / that = {ours_tp / float(b):.2f}")
        for threads, b in rp.get("batched_1khz", {}).items():
            print(f"rotorpy: batched simulator at our steps (physics RK4 at 1 kHz, SE3 control at 100 Hz), "
                  f"{args.batch} vehicles, {threads} torch thread(s): {float(b):7.1f} vehicle-s per wall s; "
                  f"our study / that = {ours_tp / float(b):.2f}")
    else:
        print(f"rotorpy: batched simulator skipped ({rp['batched_skipped']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
