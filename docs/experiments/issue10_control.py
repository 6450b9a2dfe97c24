# ruff: noqa: T201, E501  (a measuring script: it prints its figures)
"""Measurements of docs/results.md ("Fair baseline, estimation, preview"): run
`.venv/bin/python docs/experiments/issue10_control.py [sim1|preview|hover|wind|all]`.

Options reach the controllers through the gains mapping's `options` entry (companion.control.factory);
the preview's reference source is handed over by capturing the controller set simulate builds
(the mode machine does not yet publish its planned reference: this stands in for that wiring,
replaying the reference a run without preview logged, and checks it matched).
"""

from __future__ import annotations

import dataclasses
import sys
from bisect import bisect_right
from typing import Any

import companion.control.factory as factory
from companion.mission.load import load_mission
from companion.model.state import Reference
from companion.offline.simulate import simulate
from sitl_sim.plant.disturbance import ConstantDisturbance

MISSION = "config/missions/paper_sim1.yaml"


def with_options(mission: Any, kind: str, options: dict[str, Any]) -> Any:
    ctl = mission.controller
    gains = dict(ctl.gains_for(kind))
    gains["options"] = options
    field = "dq_gains" if kind == "dq" else "geometric_gains"
    return dataclasses.replace(mission, controller=dataclasses.replace(ctl, **{field: gains}))


def track(res: Any) -> str:
    s = res.summary
    tr = {k: (v if v is not None else float("nan")) for k, v in (s.get("track") or {}).items()}
    setup = s.get("setup_time_s") or float("nan")
    return (f"completed={res.completed} setup={setup:.2f}s track max={tr.get('load_pos_err_max_m', float('nan')):.4f} "
            f"rms={tr.get('load_pos_err_rms_m', float('nan')):.4f} m")


def source_from_rows(rows: list[dict[str, Any]]) -> Any:
    ts = [float(r["t_s"]) for r in rows]

    def vec(r: dict[str, Any], name: str) -> tuple[float, float, float]:
        return (float(r[name + "_x"]), float(r[name + "_y"]), float(r[name + "_z"]))

    def src(t: float) -> Reference:
        i = max(0, min(len(ts) - 2, bisect_right(ts, t) - 1))
        a, b = rows[i], rows[i + 1]
        if t >= ts[-1]:
            a = b = rows[-1]
        w = 0.0 if a is b else min(1.0, max(0.0, (t - ts[i]) / (ts[i + 1] - ts[i])))
        if a["ref_target"] != b["ref_target"]:
            w = 0.0 if w < 0.5 else 1.0

        def lerp(name: str) -> tuple[float, float, float]:
            x, y = vec(a, name), vec(b, name)
            return (x[0] + w * (y[0] - x[0]), x[1] + w * (y[1] - x[1]), x[2] + w * (y[2] - x[2]))

        tgt = a["ref_target"] if w < 0.5 else b["ref_target"]
        return Reference(t, lerp("ref_pos_enu_m"), lerp("ref_vel_enu_m_s"), lerp("ref_acc_enu_m_s2"),
                         target=str(tgt))

    return src


def run_with_source(mission: Any, kind: str, src: Any, **kw: Any) -> Any:
    orig = factory.make_controller_set

    def patched(*a: Any, **k: Any) -> Any:
        cs = orig(*a, **k)
        assert factory.set_preview_source(cs, src)
        return cs

    # the one place that builds controllers from a mission (companion.flight.step) is patched
    from companion.flight import step

    step.make_controller_set = patched
    try:
        return simulate(mission, controller=kind, **{"plots": False, **kw})
    finally:
        step.make_controller_set = orig


def sim1() -> None:
    m = load_mission(MISSION)
    for path in ("inner_loop", "torque"):
        print(path, "dq", track(simulate(m, controller="dq", attitude_path=path, plots=False)))
        for ff in ("commanded", "nominal"):
            mm = with_options(m, "geometric", {"feedforward": ff})
            print(path, "geometric", ff, track(simulate(mm, controller="geometric", attitude_path=path, plots=False)))


def preview() -> None:
    m = load_mission(MISSION)
    for kind in ("dq", "geometric"):
        base = simulate(m, controller=kind, plots=False)
        print(kind, "no preview", track(base))
        src = source_from_rows(base.rows)
        for h in (0.4, 0.6, 0.8, 1.0):
            res = run_with_source(with_options(m, kind, {"preview": {"horizon_s": h}}), kind, src)
            dev = max(abs(float(r["ref_pos_enu_m_x"]) - src(float(r["t_s"])).pos_enu_m[0]) for r in res.rows)
            print(kind, f"preview {h:.1f}s", track(res), f"(reference vs replayed plan: {dev:.1e} m)")


def figure(out: str) -> None:
    """The run behind figures/sim1_preview_dq_errors.png (dq, 0.4 s preview) into `out`."""
    m = load_mission(MISSION)
    src = source_from_rows(simulate(m, controller="dq", plots=False).rows)
    run_with_source(with_options(m, "dq", {"preview": {"horizon_s": 0.4}}), "dq", src, out_dir=out, plots=True)


def hover() -> None:
    m = load_mission(MISSION)
    vp = m.vehicle
    for scale in (1.0, 1.35, 0.65):
        plant = dataclasses.replace(vp, max_thrust_per_rotor_n=vp.max_thrust_per_rotor_n * scale)
        for est in (False, True, {"observer_rad_s": 0.0}):
            mm = with_options(m, "dq", {"estimation": est})
            print(f"thrust x{scale:.2f} estimation={est}", track(simulate(mm, controller="dq", plant_params=plant, plots=False)))


def hold_error(res: Any, after_s: float) -> float:
    rows = [r for r in res.rows if r["mode"] == "Hold"]
    if not rows:
        return float("nan")
    t0 = float(rows[0]["t_s"])
    late = [float(r["pos_err_norm_m"]) for r in rows if float(r["t_s"]) >= t0 + after_s]
    return max(late) if late else float("nan")


def wind() -> None:
    m = load_mission(MISSION)
    # a 5 s Hold (the mission's is 2 s) so the error 3 s into Hold is observable
    m = dataclasses.replace(m, phases=dataclasses.replace(m.phases, hold=dataclasses.replace(m.phases.hold, duration_s=5.0)))
    vp = m.vehicle
    plant = dataclasses.replace(vp, m_l_kg=vp.m_l_kg * 1.3)
    dist = ConstantDisturbance(force_enu_n=(0.3, 0.0, 0.0))
    for kind in ("dq", "geometric"):
        for est in (False, True, {"observer_rad_s": 0.0}):
            mm = with_options(m, kind, {"estimation": est})
            res = simulate(mm, controller=kind, plant_params=plant, disturbance=dist, plots=False)
            print(f"{kind} wind 0.3 N + load x1.3 estimation={est}", track(res),
                  f"Hold err after 3 s max={hold_error(res, 3.0) * 1000:.1f} mm")
            if est is True:  # and with preview over the plan this run flew
                mp = with_options(m, kind, {"estimation": True, "preview": {"horizon_s": 0.4}})
                rp = run_with_source(mp, kind, source_from_rows(res.rows), plant_params=plant, disturbance=dist)
                print(f"{kind} wind 0.3 N + load x1.3 estimation=True preview 0.4 s", track(rp),
                      f"Hold err after 3 s max={hold_error(rp, 3.0) * 1000:.1f} mm")


def mc(estimation: bool, out: str, attitude_path: str = "torque", runs: int = 100) -> None:
    """Sim 2 (paired Monte Carlo, seed 1) with the fair baseline, estimation off or on for both."""
    from companion.offline.montecarlo import montecarlo

    m = load_mission(MISSION)
    # set either way: missions have estimation on by default since 17 Dec, so "off" must say so
    m = with_options(with_options(m, "dq", {"estimation": estimation}), "geometric", {"estimation": estimation})
    res = montecarlo(m, runs=runs, controllers=("dq", "geometric"), seed=1, workers=1, out_dir=out, plots=True,
                     attitude_path=attitude_path)
    print(out, {k: res[k] for k in res if k not in ("runs",)})


if __name__ == "__main__" and sys.argv[1:2] == ["mc"]:
    mc(sys.argv[2] == "on", sys.argv[3], *sys.argv[4:5])
elif __name__ == "__main__" and sys.argv[1:2] == ["figure"]:
    figure(sys.argv[2])
elif __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    for name, fn in (("sim1", sim1), ("preview", preview), ("hover", hover), ("wind", wind)):
        if which in (name, "all"):
            fn()
