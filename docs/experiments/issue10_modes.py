"""Off-nominal lifts of issue 10 (part 2): the offset load, the set-down hand-over, `completed`.

    .venv/bin/python docs/experiments/issue10_modes.py [offset|setdown|all]

Each figure is one offline run (`companion.offline.simulate.simulate`, the PX4-like inner-loop
path) of a shipped mission with one thing changed. Prints one line per case.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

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


def set_down(mass_ratio: float) -> tuple[float, float, bool, str]:
    """delivery with m_l = mass_ratio·m_v: the load's speed as it touches the ground, against
    the commanded set-down speed."""
    text = (MISSIONS / "delivery.yaml").read_text()
    m_l = mass_ratio * 0.7
    text = text.replace("vehicle: ../vehicles/paper_table1.yaml",
                        f"vehicle: {{file: ../vehicles/paper_table1.yaml, m_l_kg: {m_l}}}")
    m = mission_from_text(text, "delivery (load mass)", MISSIONS)
    speed = {"v": 0.0, "down": False}

    def row(t, mode, state, step):  # type: ignore[no-untyped-def]
        z, vz = state.load_pos_enu_m[2], state.load_vel_enu_m_s[2]
        if mode == "SetDown" and not speed["down"]:
            if z <= 0.003:
                speed["down"] = True
            else:
                speed["v"] = max(speed["v"], -vz) if z < 0.02 else speed["v"]
        return None

    res = simulate(m, out_dir=None, plots=False, row_fn=row)
    return speed["v"], m.phases.set_down.speed_m_s, res.completed, str(res.summary.get("reason"))


def main(which: str) -> None:
    if which in ("offset", "all"):
        for dx in (0.0, 0.1, 0.3):
            moved, ok, why = offset_load(dx)
            print(f"offset load {dx:.1f} m: moved {100 * moved:.2f} cm in Setup+Pull; completed {ok}: {why}")
    if which in ("setdown", "all"):
        for r in (0.07, 0.2, 0.4):
            v, cmd, ok, why = set_down(r)
            print(f"set-down m_l/m_v = {r:.2f}: touchdown {v:.3f} m/s = {v / cmd:.2f}x commanded "
                  f"{cmd:g} m/s; completed {ok}: {why}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "all")
