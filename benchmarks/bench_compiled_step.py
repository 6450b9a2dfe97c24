"""What a compiled mission step would cost: the yardstick for the closed loop's remaining goals.

    python benchmarks/bench_compiled_step.py [--mission config/missions/paper_sim1.yaml]
                                             [--steps 400] [--repeat 7]

The offline closed loop spends most of each control step in Python around its compiled parts
(docs/montecarlo.md, "Where it stands"). This measures the floor a compiled mission step would
have, in one run, on the torque-level path Monte Carlo flies:

1. the Python loop (measure → `MissionStep.step` → `TorqueActuator.apply`, no run-log row) over
   `--steps` control steps of Track, from the state the mission reaches at Track's start, for
   each of the two controllers a study compares (dq and geometric);
2. the same steps as one compiled function composed of the product's own kernels — Track's
   sample (`paper._track_derivs`), the load law with integral action (`kernels.dq_load_est_k`,
   `geometric_kernels.geo_load_est_k`), the plant's fast steps (`_kernels.fast_steps`) — with the
   Python loop's bits checked at the end (the whole state after the span: equal, or the figure is
   not reported as the same flight);
3. the physics alone on those steps (the same `fast_steps` calls, the command held).

What the composition leaves out, so its figure is a floor, not a product: the mode machine's
guards and the flight envelope (a handful of comparisons each step), the run-log row, the
slack recovery and every other mode. It is not used by any command; it is here to say how far a
compiled step would move the real-time factor, measured rather than estimated.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"


def _into_track(mission: Any, controller: str) -> Any:
    """A torque-path closed loop of `controller`, flown by the Python loop to Track's first step."""
    from companion.offline.closed_loop import build_closed_loop, run_generators
    from companion.offline.measure import cargo_state_from_kinematics

    built = build_closed_loop(mission, controller=controller, plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path="torque")
    for _ in range(round(built.max_time_s / built.control_dt_s)):
        out = built.stepper.step(cargo_state_from_kinematics(built.plant.kinematics))
        built.actuator.apply(out, built.control_dt_s)
        if out.mode_step.mode == "Track":
            return built
    raise SystemExit(f"{mission.name}: the {controller} flight never reached Track")


def _compiled_span() -> Any:
    from numba import njit

    from companion.control.geometric_kernels import geo_load_est_k
    from companion.control.kernels import dq_load_est_k
    from companion.flight.trajectories.paper import _track_derivs
    from sitl_sim.plant import _kernels as K

    @njit
    def span(x, P, M, U, D, traj_k, c, ce, shared, own, t0, t_enter, n, per_step, h,  # type: ignore[no-untyped-def]
             geometric, at_uav, flat, commanded):
        t = t0
        for i in range(n):
            p, v, a, j, sn = _track_derivs(t - t_enter, traj_k)
            # (the plant's state: UAV pos 0-2, vel 3-5, quat 6-9, rates 10-12, load pos 13-15, vel 16-18)
            if geometric:
                g = geo_load_est_k(c, ce, shared, own, flat, commanded, at_uav, t, p[0], p[1], p[2], v[0],
                                   v[1], v[2], x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9],
                                   x[10], x[11], x[12], x[13], x[14], x[15], x[16], x[17], x[18], p[0], p[1],
                                   p[2], v[0], v[1], v[2], a[0], a[1], a[2], j[0], j[1], j[2], sn[0], sn[1],
                                   sn[2], 0.0, 0.0)
                thrust, tx, ty, tz = g[1], g[3][0], g[3][1], g[3][2]
            else:
                o = dq_load_est_k(c, ce, shared, own, at_uav, t, p[0], p[1], p[2], v[0], v[1], v[2],
                                  x[0], x[1], x[2], x[3], x[4], x[5], x[13], x[14], x[15], x[16], x[17],
                                  x[18], x[6], x[7], x[8], x[9], x[10], x[11], x[12], p[0], p[1], p[2], v[0],
                                  v[1], v[2], a[0], a[1], a[2], j[0], j[1], j[2], sn[0], sn[1], sn[2], 0.0,
                                  0.0)
                thrust, tx, ty, tz = o[4], o[8], o[9], o[10]
            U[0] = 1.0
            U[5], U[6], U[7], U[8] = thrust, tx, ty, tz
            _, status, _ = K.fast_steps(x, h, P, M, U, per_step, D, False)
            if status != 0:  # an event: the Python plant's slow step would take it from here
                return i
            t += per_step * h
        return n

    @njit
    def physics(x, P, M, U, D, n, per_step, h):  # type: ignore[no-untyped-def]
        for i in range(n):
            _, status, _ = K.fast_steps(x, h, P, M, U, per_step, D, False)
            if status != 0:
                return i
        return n

    return span, physics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--steps", type=int, default=400, help="control steps of Track measured")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv if argv is not None else [])

    from companion.mission.load import load_mission
    from companion.offline.measure import cargo_state_from_kinematics

    mission = load_mission(args.mission)
    span, physics = _compiled_span()
    n = args.steps
    D = np.zeros((1, 9))
    dt = 1.0 / mission.sim.control_rate_hz
    print(f"mission {mission.name}, {n} control steps of Track from its start, the load law with integral "
          f"action, torque path, physics dt {mission.sim.dt_s:g} s; best of {args.repeat}, CPU time a step:")
    all_same = True
    for controller in ("dq", "geometric"):

        def start(controller: str = controller) -> tuple[Any, tuple[Any, ...]]:
            built = _into_track(mission, controller)
            machine, plant = built.stepper.machine, built.plant
            ctrl = machine.controllers.load
            consts, shared, own = ctrl._est
            law = ctrl.inner
            per_step = round(built.control_dt_s / plant.dt_s)
            a = (plant._x.copy(), plant._P, plant._M.copy(), plant._U.copy(), D, machine._traj._k, law._c,
                 consts, shared.copy(), own.copy(), plant.t_s, machine._t_enter, n, per_step, plant.dt_s,
                 controller == "geometric", ctrl._fused_at_uav, getattr(law, "_flat", False),
                 getattr(law, "_commanded", False))
            return built, a

        _, a = start()
        span(*a)  # compile
        physics(a[0], a[1], a[2], a[3], D, 1, a[13], a[14])
        best_c = best_py = best_ph = float("inf")
        same = True
        for _ in range(max(1, args.repeat)):
            built, a = start()
            t0 = time.process_time()
            done = span(*a)
            best_c = min(best_c, (time.process_time() - t0) / max(done, 1))
            # the Python loop from the same state, over the same steps
            stepper, plant, act, cdt = built.stepper, built.plant, built.actuator, built.control_dt_s
            t0 = time.process_time()
            out = None
            for _ in range(done):
                out = stepper.step(cargo_state_from_kinematics(plant.kinematics))
                act.apply(out, cdt)
            best_py = min(best_py, (time.process_time() - t0) / max(done, 1))
            in_track = done == n and out is not None and out.mode_step.mode == "Track"
            same = same and in_track and np.array_equal(a[0][:19], plant._x[:19])
            x = a[0].copy()
            t0 = time.process_time()
            physics(x, a[1], a[2], a[3], D, done, a[13], a[14])
            best_ph = min(best_ph, (time.process_time() - t0) / max(done, 1))
        print(f"{controller}:")
        print(f"  Python loop (measure, mission step, physics; no row): {best_py * 1e6:6.1f} us = "
              f"{dt / best_py:6.0f}x real time; closed loop / physics alone = {best_ph / best_py:.2f}")
        print(f"  compiled composition of the same kernels:           {best_c * 1e6:6.1f} us = "
              f"{dt / best_c:6.0f}x real time; closed loop / physics alone = {best_ph / best_c:.2f}")
        print(f"  physics alone (the same fast steps, command held):  {best_ph * 1e6:6.1f} us")
        print(f"  compiled / Python: {best_py / best_c:.1f}x faster; the same flight to the last bit: {same}")
        all_same = all_same and same
    return 0 if all_same else 1


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
