"""The closed loop's per-step measurement shortcut gives the numbers of the plain version: the
`CargoState` from `Plant.kinematics` equals the one from `Plant.state`, on a plant that moves."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.mission.load import load_mission
from companion.offline.closed_loop import build_closed_loop, run_generators
from companion.offline.measure import cargo_state_from_kinematics, cargo_state_from_plant

MISSION = Path(__file__).resolve().parent.parent / "config" / "missions" / "paper_sim1.yaml"


@pytest.fixture(scope="module")
def sim1():
    return load_mission(MISSION)


def test_the_measurement_from_kinematics_is_the_measurement_from_state(sim1) -> None:
    built = build_closed_loop(sim1, controller="dq", plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path="torque")
    plant, seen = built.plant, 0
    for _ in range(400):  # 4 s: lift-off, the cable goes taut, the load leaves the ground
        s = cargo_state_from_kinematics(plant.kinematics)
        assert s == cargo_state_from_plant(plant.state)
        out = built.stepper.step(s)
        seen += out.mode_step.mode != "Setup"
        built.actuator.apply(out, built.control_dt_s)
    assert seen > 0  # the check ran past the first mode, on a moving plant
    assert abs(plant.state.uav_pos_enu_m[2] - sim1.scenario.uav_pos_enu_m[2]) > 0.05


def test_the_cached_debug_format_writes_the_text_of_the_per_item_one() -> None:
    import random

    from companion.logs.runlog import _debug_json, _debug_json_items

    rnd = random.Random(7)
    specials = [0.0, -0.0, 1e-320, -5e-324, 1e300, -1e300, 1.0 / 3.0, 123456789.123, 2.5e-10]
    for _ in range(2000):
        n = rnd.randint(1, 6)
        vals = [rnd.choice(specials) if rnd.random() < 0.3
                else rnd.uniform(-1e3, 1e3) * 10 ** rnd.randint(-12, 12) for _ in range(n)]
        dbg = {f"k{i}_x.y-z": v for i, v in enumerate(vals)}
        assert _debug_json(dbg) == _debug_json_items(dbg)
    # non-finite, an int, a key needing quotes, a list, a sum that overflows
    for odd in ({"a": float("nan"), "b": 1.0}, {"a": 1, "b": 2.0}, {"a b": 1.0}, {"a": [1.0, 2.0]},
                {"a": 1e308, "b": 1e308}):
        assert _debug_json(odd) == _debug_json_items(odd)


def test_the_torque_path_makes_no_setpoint_and_the_inner_loop_refuses_a_step_without_one(sim1) -> None:
    """The torque path's plant takes the Command's thrust and torque: its step makes no MAVLink
    setpoint; the stand-in inner loop, which flies setpoints, says so in one line if given one."""
    from companion.offline.closed_loop import InnerLoopActuator, SimulationError

    torque = build_closed_loop(sim1, controller="dq", plant_params=None, disturbance=None,
                               rng=run_generators(0)["plant"], attitude_path="torque")
    inner = build_closed_loop(sim1, controller="dq", plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path="inner_loop")
    s = cargo_state_from_kinematics(torque.plant.kinematics)
    out = torque.stepper.step(s)
    assert out.setpoint is None and out.mode_step.command.thrust_n > 0.0
    torque.actuator.apply(out, torque.control_dt_s)  # flies on
    assert torque.plant.t_s == pytest.approx(torque.control_dt_s)
    flown = inner.stepper.step(cargo_state_from_kinematics(inner.plant.kinematics))
    assert flown.setpoint is not None and flown.mode_step.command == out.mode_step.command
    assert isinstance(inner.actuator, InnerLoopActuator)
    with pytest.raises(SimulationError, match="no setpoint"):
        inner.actuator.apply(out, inner.control_dt_s)
