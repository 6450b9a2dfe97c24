"""Off-nominal lifts on the physics (issue 10): a load where the mission does not expect it, the
set-down hand-over for heavier loads, and `simulate` refusing what `fly` refuses before take-off.
Offline runs of shipped missions with one thing changed (docs/experiments/issue10_modes.py
prints the same figures for more cases)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import MISSIONS, experiment

from companion.flight.preflight import preflight_message, preflight_problems, preflight_warnings
from companion.flight.step import thrust_mapper
from companion.mission.load import mission_from_text
from companion.offline.closed_loop import SimulationError, build_closed_loop
from companion.offline.measure import cargo_state_from_plant
from companion.offline.simulate import simulate


def _mission(name: str, *swaps: tuple[str, str]) -> Any:
    text = (MISSIONS / f"{name}.yaml").read_text()
    for old, new in swaps:
        assert old in text
        text = text.replace(old, new)
    return mission_from_text(text, f"{name} (test)", MISSIONS)


def _first_state(m: Any) -> Any:
    built = build_closed_loop(m, controller=None, plant_params=None, disturbance=None,
                              rng=np.random.default_rng(0), attitude_path="inner_loop")
    return cargo_state_from_plant(built.plant.state)


VEHICLE = "vehicle: ../vehicles/paper_table1.yaml"
HEAVY = (VEHICLE, "vehicle: {file: ../vehicles/paper_table1.yaml, m_l_kg: 1.0}")  # beyond the thrust margin


def test_a_load_away_from_where_the_mission_expects_it_is_not_dragged():
    # paper_sim1's Setup target is over the origin; the load lies 0.3 m away (the UAV beside it)
    m = _mission("paper_sim1",
                 ("load_pos_enu_m: [0.0, 0.0, 0.0]", "load_pos_enu_m: [0.3, 0.0, 0.0]"),
                 ("uav_pos_enu_m: [0.15, 0.0, 0.0]", "uav_pos_enu_m: [0.45, 0.0, 0.0]"))
    xy: list[tuple[float, float]] = []

    def row(t, mode, state, step):  # type: ignore[no-untyped-def]
        if mode in ("Setup", "Pull"):
            xy.append((state.load_pos_enu_m[0], state.load_pos_enu_m[1]))

    res = simulate(m, plots=False, row_fn=row, stop_after_mode="Track")
    assert res.completed, res.summary["reason"]
    assert max(math.dist(p, xy[0]) for p in xy) < 0.01  # moved < 1 cm in Setup and Pull
    # and the operator is told before take-off (fly prints it, simulate logs it)
    state = _first_state(m)
    (warning,) = preflight_warnings(state, m)
    assert "phases.setup.target_enu_m" in warning and "0.42 m from the measured load" in warning


@pytest.mark.parametrize("mass_ratio,estimation", [(0.1, "true"), (0.4, "true"), (0.4, "false")])
def test_set_down_touches_down_at_the_commanded_speed(mass_ratio: float, estimation: str):
    # estimation off too: no integral to wind the fed-forward weight out once the load is down
    touch = experiment("issue10_modes").set_down(mass_ratio, f"estimation: {estimation}")
    assert touch.completed, touch.reason
    assert touch.down
    assert touch.speed_m_s <= 1.5 * touch.commanded_m_s, touch


def test_simulate_refuses_what_fly_refuses_with_the_same_line():
    # a load too heavy for the thrust margin: fly stops before arming; simulate must too
    m = _mission("paper_sim1", HEAVY)
    with pytest.raises(SimulationError) as ei:
        simulate(m, plots=False)
    problems, _ = preflight_problems(_first_state(m), m, thrust_mapper(m))
    assert str(ei.value) == preflight_message(problems)
    assert str(ei.value).startswith("pre-flight check failed: thrust margin") and "\n" not in str(ei.value)


def test_cli_simulate_refusal_is_one_line_exit_2(tmp_path: Path, capsys):
    from companion.cli import main

    text = (MISSIONS / "paper_sim1.yaml").read_text().replace(*HEAVY)
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "paper_table1.yaml").write_text(
        (MISSIONS.parent / "vehicles" / "paper_table1.yaml").read_text())
    (tmp_path / "missions").mkdir()
    path = tmp_path / "missions" / "heavy.yaml"
    path.write_text(text)
    rc = main(["simulate", str(path), "--out", str(tmp_path / "run"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "pre-flight check failed: thrust margin" in err and len(err.strip().splitlines()) == 1
