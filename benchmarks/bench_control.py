"""Controller step time: median µs per `update` (control law + attitude extraction + rate
feed-forward + attitude law), DQ and geometric side by side, on a set of realistic taut/slack
states. Run: `python benchmarks/bench_control.py` (target: DQ ≤ 20 µs median). It also times the
DQ load law with estimation and preview on (companion.control.{estimation,preview}) as ratios to
the plain law timed in the same loop, and the cost of every law (with and without the integral
action) in units of a fixed plain-Python call timed in the same loop (`cable_state`), the figure to
compare before/after a change: run the bench on both trees and compare the units.

`python benchmarks/bench_control.py --closed-loop` also flies each controller family (default and
Table I gains) on sitl_sim through both output paths and prints: the time after which the swing
stays below 1° from a swinging start (15°, 0.3 m/s, load 14 cm off), the final hover error, and the
max / RMS load error on a 1 m, 8 s circle after the first 4 s.

`python benchmarks/bench_control.py --sim1-smoothed TAU` flies Sim 1 with the Track reference's
acceleration steps blended over TAU s (the `paper_table1` trajectory's `blend_s`; docs/sim1_tuning.md
§4; not the Table I trajectory)."""

from __future__ import annotations

import math
import statistics
import sys
import timeit
from collections.abc import Callable

import numpy as np

from companion.control.base import Controller
from companion.control.factory import make_controller_set
from companion.control.samples import random_inputs
from companion.model.state import CargoParams, CargoState, Reference
from companion.offline.measure import cargo_state_from_plant

N_STATES = 64
NUMBER = 5
REPEAT = 101


def _cases(seed: int = 0) -> list[tuple[CargoState, Reference, Reference]]:
    rng = np.random.default_rng(seed)
    return [random_inputs(rng, CargoParams()) for _ in range(N_STATES)]


def _preview_of(ctl):  # type: ignore[no-untyped-def]
    from companion.control.preview import PreviewController

    while not isinstance(ctl, PreviewController):
        ctl = getattr(ctl, "inner", None)
        if ctl is None:
            return None
    return ctl


def _updates(ctl: Controller, pairs: list[tuple[CargoState, Reference]]) -> Callable[[], None]:
    """A callable that runs ctl.update over the (state, reference) pairs once."""
    pv = _preview_of(ctl)
    # preview: a source that plans exactly the case's (constant) reference, so the window is
    # evaluated every step (the worst case: n_points samples of the source)
    srcs = [(lambda t, r=ref: r) for _, ref in pairs]

    def run(upd=ctl.update, pairs=pairs, pv=pv, srcs=srcs) -> None:  # type: ignore[no-untyped-def]
        for (st, ref), src in zip(pairs, srcs, strict=True):
            if pv is not None:
                pv.set_source(src)
            upd(st, ref)

    return run


def _interleaved_us(fns: dict[str, Callable[[], None]], n_updates: int) -> dict[str, list[float]]:
    """{name: [µs per update]}: REPEAT rounds, each timing every callable NUMBER times in turn."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(REPEAT):
        for name, fn in fns.items():
            times[name].append(timeit.timeit(fn, number=NUMBER) / (NUMBER * n_updates) * 1e6)
    return times


def bench_pair(role: str, cases, options=None) -> dict[str, tuple[float, float]]:  # type: ignore[no-untyped-def]
    """{kind: (median, min)} µs per update over REPEAT interleaved timings (dq, geometric, dq, …)
    of NUMBER passes over the states. The median is the figure of merit; the min shows the cost on
    an unloaded core (the machine is shared, so the median moves with the other load; interleaving
    keeps the two kinds under the same load)."""
    fns = {}
    for kind in ("dq", "geometric"):
        try:
            gains = None if options is None else {"options": options}
            ctl = getattr(make_controller_set(kind, CargoParams(), gains), role)
        except ImportError:
            continue
        fns[kind] = _updates(ctl, [(st, ru if role == "pose" else rl) for st, ru, rl in cases])
    times = _interleaved_us(fns, len(cases))
    return {k: (statistics.median(v), min(v)) for k, v in times.items()}


VARIANTS = {
    "plain": None,
    "+estimation": {"estimation": True},
    "+preview (24 samples)": {"preview": True},
    "+estimation+preview": {"estimation": True, "preview": True},
}


def bench_variants(cases):  # type: ignore[no-untyped-def]
    """[(label, median ratio to plain, median µs)] for the DQ load law with each option set of
    VARIANTS, all timed interleaved in one loop so the machine's load falls on each alike."""
    pairs = [(st, rl) for st, _ru, rl in cases]
    fns = {}
    for label, opts in VARIANTS.items():
        ctl = make_controller_set("dq", CargoParams(), None if opts is None else {"options": opts}).load
        fns[label] = _updates(ctl, pairs)
    times = _interleaved_us(fns, len(pairs))
    base = statistics.median(times["plain"])
    return [(k, statistics.median(v) / base, statistics.median(v)) for k, v in times.items()]


COST_LAWS = {
    "dq load": ("dq", "load", None),
    "dq pose": ("dq", "pose", None),
    "geometric load": ("geometric", "load", None),
    "geometric pose": ("geometric", "pose", None),
    "dq load +estimation": ("dq", "load", {"estimation": True}),
    "geometric load +estimation": ("geometric", "load", {"estimation": True}),
}


Case = tuple[CargoState, Reference, Reference]


def _baseline(cases: list[Case]) -> Callable[[], None]:
    """The unit of cost: one call of companion.model.cargo.cable_state per case (a small
    plain-Python model function, unchanged by the controller work), so figures from two runs
    (branches, machines, loads) compare as ratios."""
    from companion.model.cargo import cable_state

    args = [(st.uav_pos_enu_m, st.uav_vel_enu_m_s, st.load_pos_enu_m, st.load_vel_enu_m_s)
            for st, _, _ in cases]

    def run() -> None:
        for a in args:
            cable_state(*a)

    return run


def bench_cost_units(cases: list[Case]) -> list[tuple[str, float, float]]:
    """[(label, µs median, median ratio to the baseline)] for each law of COST_LAWS: every round
    times the baseline and then each law, so they all see the same machine load; the ratio is the
    median over rounds of law time / baseline time."""
    fns: dict[str, Callable[[], None]] = {"baseline": _baseline(cases)}
    for label, (kind, role, opts) in COST_LAWS.items():
        gains = None if opts is None else {"options": opts}
        ctl = getattr(make_controller_set(kind, CargoParams(), gains), role)
        fns[label] = _updates(ctl, [(st, ru if role == "pose" else rl) for st, ru, rl in cases])
    times = _interleaved_us(fns, len(cases))
    base = times.pop("baseline")
    return [(k, statistics.median(v), statistics.median(b / a for a, b in zip(base, v, strict=True)))
            for k, v in times.items()]


CONTROL_DT = 0.01


def fly_controller(ctl, plant, ref_fn, duration_s: float, path: str):  # type: ignore[no-untyped-def]
    """Fly one controller (no mode machine) on the plant at 100 Hz for duration_s, through the
    torque path (Plant.step_wrench) or the autopilot path ("autopilot": InnerLoopSim.step_attitude
    with the rate feed-forward); [(t, plant state, command)] per step. tests/test_dq_control.py
    flies its closed loops with it too."""
    from sitl_sim.plant.inner_loop import InnerLoopSim

    il = InnerLoopSim(plant) if path == "autopilot" else None
    out = []
    for _ in range(round(duration_s / CONTROL_DT)):
        s = plant.state
        cmd = ctl.update(cargo_state_from_plant(s), ref_fn(s.t_s))
        if il is None:
            plant.step_wrench(cmd.thrust_n, cmd.torque_flu_nm, round(CONTROL_DT / plant.dt_s))
        else:
            il.step_attitude(cmd.quat_wxyz, il.thrust_curve.newton_to_norm(cmd.thrust_n), CONTROL_DT,
                             cmd.body_rate_ff_flu_rad_s)
        out.append((s.t_s, s, cmd))
    return out


def _circle_ref(t: float) -> Reference:
    r, w = 1.0, 2 * math.pi / 8.0
    c, s = math.cos(w * t), math.sin(w * t)
    return Reference(
        t, (r * c - 1.0, r * s, 1.0), (-r * w * s, r * w * c, 0.0), (-r * w * w * c, -r * w * w * s, 0.0),
        (r * w**3 * s, -r * w**3 * c, 0.0), (r * w**4 * c, r * w**4 * s, 0.0),
    )


def closed_loop_figures() -> None:
    from companion.control.gains import dq_gains_to_mapping, paper_gains
    from companion.mission.load import cargo_params_from_vehicle
    from companion.model.cargo import cable_state, swing_angle_rad
    from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
    from sitl_sim.plant.physics import Plant

    vp = load_vehicle(DEFAULT_VEHICLE_PATH)
    params = cargo_params_from_vehicle(vp)
    l = vp.cable_length_m
    paper = dq_gains_to_mapping(paper_gains())
    print("closed loop on sitl_sim (load controller, 100 Hz control, 1 kHz physics)")
    print(f"{'family':<10} {'gains':<8} {'path':<10} {'swing<1° after s':>17} {'hover err m':>12} "
          f"{'circle max m':>13} {'circle rms m':>13}")
    for kind in ("dq", "geometric"):
        for label, gains in (("default", None), ("table1", paper)):
            g = gains if kind == "dq" or gains is None else {"match_dq": gains}
            for path in ("torque", "autopilot"):
                ctl = make_controller_set(kind, params, g).load
                plant = Plant(vp, dt_s=0.001)
                a = math.radians(15.0)
                lp = (0.1, -0.1, 1.0)
                plant.set_state(uav_pos_enu_m=(lp[0] + l * math.sin(a), lp[1], lp[2] + l * math.cos(a)),
                                load_pos_enu_m=lp, load_vel_enu_m_s=(0.3, 0, 0), uav_vel_enu_m_s=(0.3, 0, 0))
                log = fly_controller(ctl, plant, lambda t: Reference(t, (0.0, 0.0, 1.0)), 8.0, path)
                swing = []
                for t, s, _ in log:
                    q, _, _ = cable_state(
                        s.uav_pos_enu_m, s.uav_vel_enu_m_s, s.load_pos_enu_m, s.load_vel_enu_m_s
                    )
                    swing.append((t, math.degrees(swing_angle_rad(q))))
                late = [t for t, sw in swing if sw > 1.0]
                settle = f"{late[-1] + CONTROL_DT:.2f}" if late else "0.00"
                if late and late[-1] > 8.0 - 2 * CONTROL_DT:
                    settle = "never (8 s)"
                hover_err = math.dist(log[-1][1].load_pos_enu_m, (0.0, 0.0, 1.0))
                ctl.reset()
                plant = Plant(vp, dt_s=0.001)
                p0 = _circle_ref(0.0).pos_enu_m
                plant.set_state(uav_pos_enu_m=(p0[0], p0[1], p0[2] + l), load_pos_enu_m=p0)
                log = fly_controller(ctl, plant, _circle_ref, 12.0, path)
                errs = [math.dist(s.load_pos_enu_m, _circle_ref(t).pos_enu_m) for t, s, _ in log if t >= 4.0]
                rms = math.sqrt(sum(e * e for e in errs) / len(errs))
                print(f"{kind:<10} {label:<8} {path:<10} {settle:>17} {hover_err:12.4f} "
                      f"{max(errs):13.4f} {rms:13.4f}")


def sim1_smoothed(tau_s: float) -> None:
    """Sim 1 (config/missions/paper_sim1.yaml) with the Track reference blended over tau_s: the
    `paper_table1` trajectory's `blend_s` parameter (companion.flight.trajectories.PaperTrack: the Table I
    profile convolved with the jerk-limited kernel k(s) = (140/τ) u³(1 − u)³, u = s/τ, on [0, τ]).
    NOT the Table I trajectory; blend_s 0.5 is config/missions/paper_sim1_smoothed.yaml
    (docs/sim1_tuning.md §4)."""
    import dataclasses

    from companion.mission.load import load_mission
    from companion.offline.simulate import simulate

    base = load_mission("config/missions/paper_sim1.yaml")
    track = dataclasses.replace(base.phases.track, params={"blend_s": tau_s})
    mission = dataclasses.replace(base, phases=dataclasses.replace(base.phases, track=track))
    print(f"Sim 1, Track reference blended over tau = {tau_s} s (NOT the Table I trajectory)")
    for kind in ("dq", "geometric"):
        for path in ("inner_loop", "torque"):
            s = simulate(mission, controller=kind, attitude_path=path, plots=False).summary
            t = s["track"]
            mx, rms, cab = t["load_pos_err_max_m"], t["load_pos_err_rms_m"], t["cable_dir_err_max_deg"]
            print(f"{kind:<10} {path:<10} completed {s['completed']!s:<5} max {mx:.4f} m "
                  f"rms {rms:.4f} m cable err max {cab:.2f} deg")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--sim1-smoothed" in argv:
        i = argv.index("--sim1-smoothed")
        sim1_smoothed(float(argv[i + 1]) if i + 1 < len(argv) else 0.5)
        return 0
    cases = _cases()
    print(f"controller step: {REPEAT} repeats x {NUMBER} passes x {N_STATES} states, µs per update")
    print(f"{'role':<6} {'dq median':>10} {'dq min':>8} {'geo median':>11} {'geo min':>8} {'geo/dq':>7}")
    results = {}
    nan = (float("nan"), float("nan"))
    for role in ("load", "pose"):
        r = bench_pair(role, cases)
        dq, geo = r["dq"], r.get("geometric", nan)
        results[role] = (dq, geo)
        print(f"{role:<6} {dq[0]:10.2f} {dq[1]:8.2f} {geo[0]:11.2f} {geo[1]:8.2f} {geo[0] / dq[0]:7.2f}")
    ok = all(v[0][0] <= 20.0 for v in results.values())
    print(f"target DQ <= 20 µs median: {'met' if ok else 'NOT met'}")
    print("load law with the wrappers (DQ; timed interleaved with the plain law, ratio of medians):")
    for label, ratio, med in bench_variants(cases):
        print(f"  {label:<22} {med:8.2f} µs median  {ratio:5.2f}x plain")
    print("cost in units of one cable_state call (model.cargo, plain Python; interleaved per round):")
    print("  compare these units between two runs (e.g. main and a branch): they absorb the machine's load")
    for label, med, units in bench_cost_units(cases):
        print(f"  {label:<28} {med:8.2f} µs median  {units:6.2f} units")
    if "--closed-loop" in argv:
        closed_loop_figures()
    return 0


if __name__ == "__main__":
    sys.exit(main())
