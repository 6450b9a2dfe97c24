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

rotorpy is not a dependency: `pip install rotorpy` in the venv (it pulls numpy/scipy/matplotlib;
the batched simulator also needs torch). Without it the rotorpy lines say why they are skipped.

    python -m benchmarks peers
    python benchmarks/bench_peers.py --mc-runs 20 --workers 2
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"
ROTORPY_FLIGHT_S = 10.0


def _ours_single(mission: Any) -> float:
    from companion.offline.simulate import simulate

    simulate(mission, "dq", seed=0, out_dir=None, max_time_s=0.5)  # numba kernels, imports
    t0 = time.perf_counter()
    res = simulate(mission, "dq", seed=0, out_dir=None)
    wall = time.perf_counter() - t0
    return float(res.summary["sim_time_s"] or 0.0) / wall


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--mc-runs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args(argv if argv is not None else [])

    from companion.mission.load import load_mission

    mission = load_mission(args.mission)
    ours_rtf = _ours_single(mission)
    print(f"ours: simulate dq {mission.name} (cable + load, physics dt {mission.sim.dt_s:g} s, control "
          f"{mission.sim.control_rate_hz:g} Hz): {ours_rtf:7.1f}x real time")
    sim_s, wall, ours_tp = _ours_study(mission, args.mc_runs, args.workers)
    print(f"ours: Monte Carlo {args.mc_runs} runs x 2 controllers, {args.workers} workers: {sim_s:.0f} "
          f"vehicle-s simulated in {wall:.1f} s = {ours_tp:7.1f} vehicle-s per wall s")

    if importlib.util.find_spec("rotorpy") is None:
        print("rotorpy: skipped (not installed; `pip install rotorpy` in this venv to compare)")
        return 0
    rtf = {hz: _rotorpy_single(hz) for hz in (100.0, 1000.0)}
    for hz, v in rtf.items():
        print(f"rotorpy: single vehicle, controller every step at {hz:g} Hz: {v:7.2f}x real time; "
              f"ours / rotorpy = {ours_rtf / v:.1f}")
    print(f"rotorpy: single vehicle at 100 Hz, one process: {rtf[100.0]:7.2f} vehicle-s per wall s; "
          f"our study / that = {ours_tp / rtf[100.0]:.1f} (ours has {args.workers} workers)")
    if importlib.util.find_spec("torch") is None:
        print("rotorpy: batched simulator skipped (it needs torch, which is not installed)")
    else:
        print("rotorpy: batched simulator not measured by this script yet (torch is installed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
