# ruff: noqa: T201, E501  (a measuring script: it prints its figures)
"""Off-nominal lifts of issue 10 (part 2): the offset load, the set-down hand-over, `completed`.

    .venv/bin/python docs/experiments/issue10_modes.py [offset|setdown|wind|sim1|all]
    .venv/bin/python docs/experiments/issue10_modes.py paired RUNS_ON RUNS_OFF   (two Monte Carlo
        output directories of the same study, estimation on and off: paired differences)

Each figure is one offline run (`companion.offline.simulate.simulate`, the PX4-like inner-loop
path) of a shipped mission with one thing changed. Prints one line per case.
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.mission.load import mission_from_text
from companion.offline.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "config" / "missions"


def offset_load(dx_m: float) -> tuple[float, bool, str]:
    """paper_sim1 (its Setup target over the expected load at the origin) with the load dx_m
    away: how far the load moves over the ground during Setup and Pull."""
    text = (MISSIONS / "paper_sim1.yaml").read_text()
    text = text.replace("load_pos_enu_m: [0.0, 0.0, 0.0]", f"load_pos_enu_m: [{dx_m}, 0.0, 0.0]")
    text = text.replace("uav_pos_enu_m: [0.15, 0.0, 0.0]", f"uav_pos_enu_m: [{dx_m + 0.15}, 0.0, 0.0]")
    m = mission_from_text(text, "paper_sim1 (offset load)", MISSIONS)
    xy: list[tuple[float, float]] = []

    def row(t, mode, state, step):  # type: ignore[no-untyped-def]
        if mode in ("Setup", "Pull"):
            xy.append((state.load_pos_enu_m[0], state.load_pos_enu_m[1]))
        return None

    res = simulate(m, out_dir=None, plots=False, row_fn=row, stop_after_mode="Track")
    moved = max(math.dist(p, xy[0]) for p in xy)
    return moved, res.completed, str(res.summary.get("reason"))


@dataclass(frozen=True, slots=True)
class Touchdown:
    """How the load met the ground in SetDown: its peak downward speed in the last 2 cm, whether
    it got down (≤ 3 mm), against the commanded set-down speed; and how the run ended."""

    speed_m_s: float
    down: bool
    commanded_m_s: float
    completed: bool
    reason: str


def set_down(mass_ratio: float, controller_line: str = "") -> Touchdown:
    """delivery with m_l = mass_ratio·m_v (and `controller_line` added to its controller
    section): the load's speed as it touches the ground (tests/test_offnominal.py bounds it)."""
    text = (MISSIONS / "delivery.yaml").read_text()
    assert "  type: dq\n" in text and "vehicle: ../vehicles/paper_table1.yaml" in text  # what is swapped
    if controller_line:
        text = text.replace("  type: dq\n", f"  type: dq\n  {controller_line}\n", 1)
    m_l = mass_ratio * 0.7
    text = text.replace("vehicle: ../vehicles/paper_table1.yaml",
                        f"vehicle: {{file: ../vehicles/paper_table1.yaml, m_l_kg: {m_l}}}")
    m = mission_from_text(text, "delivery (load mass)", MISSIONS)
    touch = {"v": 0.0, "down": False}

    def row(t, mode, state, step):  # type: ignore[no-untyped-def]
        z, vz = state.load_pos_enu_m[2], state.load_vel_enu_m_s[2]
        if mode == "SetDown" and not touch["down"]:
            if z <= 0.003:
                touch["down"] = True
            elif z < 0.02:
                touch["v"] = max(touch["v"], -vz)

    res = simulate(m, out_dir=None, plots=False, row_fn=row)
    return Touchdown(float(touch["v"]), bool(touch["down"]), m.phases.set_down.speed_m_s, res.completed,
                     str(res.summary.get("reason")))


def _with_controller(name: str, line: str) -> object:
    """A shipped mission with one line added to its controller section."""
    text = (MISSIONS / f"{name}.yaml").read_text().replace("  type: dq\n", f"  type: dq\n  {line}\n", 1)
    return mission_from_text(text, f"{name} ({line})", MISSIONS)


def hold_error_after(rows: list[tuple[float, str, float]], after_s: float) -> float:
    hold = [(t, e) for t, mode, e in rows if mode == "Hold"]
    return max(e for t, e in hold if t >= hold[0][0] + after_s) if hold else float("nan")


def wind() -> None:
    """0.3 N wind on the UAV (+x) and a load 30 % heavier than the mission says, Hold 5 s."""
    import dataclasses

    from sitl_sim.plant.disturbance import ConstantDisturbance

    for kind in ("dq", "geometric"):
        for line in ("estimation: false", "estimation: true", "preview: {horizon_s: 0.4}"):
            m = _with_controller("paper_sim1", line)
            m = dataclasses.replace(m, phases=dataclasses.replace(  # type: ignore[attr-defined]
                m.phases, hold=dataclasses.replace(m.phases.hold, duration_s=5.0)))  # type: ignore[attr-defined]
            plant = dataclasses.replace(m.vehicle, m_l_kg=m.vehicle.m_l_kg * 1.3)  # type: ignore[attr-defined]
            rows: list[tuple[float, str, float]] = []

            def row(t, mode, state, step, rows=rows):  # type: ignore[no-untyped-def]
                rows.append((t, mode, math.dist(state.load_pos_enu_m, step.reference.pos_enu_m)))

            res = simulate(m, controller=kind, plant_params=plant, plots=False, row_fn=row,  # type: ignore[arg-type]
                           disturbance=ConstantDisturbance(force_enu_n=(0.3, 0.0, 0.0)))
            track_max = max((e for _, mode, e in rows if mode == "Track"), default=float("nan"))
            print(f"wind 0.3 N + load x1.3, {kind}, {line}: completed {res.completed} "
                  f"({res.summary.get('reason')}); Track max {track_max:.4f} m; "
                  f"Hold error from 3 s {1000 * hold_error_after(rows, 3.0):.1f} mm")


def sim1() -> None:
    """Sim 1 (paper_sim1: the Table I Track profile), inner-loop path, through the mission file."""
    for kind in ("dq", "geometric"):
        for line in ("estimation: false", "estimation: true", "preview: {horizon_s: 0.4}",
                     "estimation: false\n  preview: {horizon_s: 0.4}"):
            m = _with_controller("paper_sim1", line)
            res = simulate(m, controller=kind, plots=False)  # type: ignore[arg-type]
            tr = {k: (v if v is not None else float("nan")) for k, v in (res.summary.get("track") or {}).items()}
            print(f"sim1 {kind}, {line.replace(chr(10) + '  ', ', ')}: Track max "
                  f"{tr.get('load_pos_err_max_m', float('nan')):.4f} rms {tr.get('load_pos_err_rms_m', float('nan')):.4f} m")


def main(which: str) -> None:
    if which in ("wind", "all"):
        wind()
    if which in ("sim1", "all"):
        sim1()
    if which in ("offset", "all"):
        for dx in (0.0, 0.1, 0.3):
            moved, ok, why = offset_load(dx)
            print(f"offset load {dx:.1f} m: moved {100 * moved:.2f} cm in Setup+Pull; completed {ok}: {why}")
    if which in ("setdown", "all"):
        for r, line in itertools.product((0.07, 0.2, 0.4), ("", "estimation: false")):
            td = set_down(r, line)
            v, cmd = td.speed_m_s, td.commanded_m_s
            print(f"set-down m_l/m_v = {r:.2f} {line or '(mission default)'}: touchdown {v:.3f} m/s = {v / cmd:.2f}x commanded "
                  f"{cmd:g} m/s; completed {td.completed}: {td.reason}")


def paired(dir_on: str, dir_off: str) -> None:
    """Per-run paired L2 differences between two Monte Carlo studies of the same seed (the same
    plants and disturbances: checked), and dq − geometric within each."""
    import json
    import statistics as st

    def load(d: str) -> dict[int, dict[str, Any]]:
        runs = (json.loads(line) for line in (Path(d) / "runs.jsonl").read_text().splitlines())
        return {r["run"]: r for r in runs if "run" in r}

    def ci(xs: list[float]) -> str:
        m, h = st.mean(xs), 1.96 * st.stdev(xs) / math.sqrt(len(xs))
        return f"mean {m:+.5f}, 95 % CI [{m - h:+.5f}, {m + h:+.5f}]"

    on, off = load(dir_on), load(dir_off)
    assert on.keys() == off.keys() and all(on[i]["plant"] == off[i]["plant"] for i in on), "not paired"
    for name, runs in (("on", on), ("off", off)):
        for c in ("dq", "geometric"):
            ok = [r[c] for r in runs.values() if r[c]["completed"]]
            l2 = [r["l2_err_m_s05"] for r in ok]
            print(f"estimation {name}, {c}: completed {len(ok)}/{len(runs)}, L2 {st.mean(l2):.4f} ± "
                  f"{st.stdev(l2):.4f}, max error mean {st.mean(r['err_max_m'] for r in ok):.4f} m")
        d = [runs[i]["dq"]["l2_err_m_s05"] - runs[i]["geometric"]["l2_err_m_s05"] for i in runs]
        print(f"estimation {name}, dq − geometric L2: dq lower in {sum(x < 0 for x in d)}/{len(d)}, {ci(d)}")
    for c in ("dq", "geometric"):
        d = [on[i][c]["l2_err_m_s05"] - off[i][c]["l2_err_m_s05"] for i in on]
        print(f"{c}, on − off L2: on lower in {sum(x < 0 for x in d)}/{len(d)}, {ci(d)}")


if __name__ == "__main__" and sys.argv[1:2] == ["paired"]:
    paired(sys.argv[2], sys.argv[3])
elif __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "all")
