"""sitl_sim.plant.physics / inner_loop: how a span of physics steps is cut into kernel calls
(chunks of disturbance draws, a step redone by the event logic) does not change the result: one
call of n steps, n calls of one step and calls of 7 steps give the same states bit for bit, with
a disturbance drawn per step and events (the cable going taut, the load lifting off) inside the
spans. (The plant's clock adds each call's steps × dt, so its time agrees to round-off only.)"""

from __future__ import annotations

import numpy as np
import pytest

from sitl_sim.plant.disturbance import ConstantDisturbance, WhiteNoiseDisturbance
from sitl_sim.plant.inner_loop import InnerLoopSim
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.physics import Plant

N = 2500  # more than two disturbance chunks of 1024 steps


def _plant(disturbed: bool) -> Plant:
    params = load_vehicle()
    dist = None
    if disturbed:
        dist = WhiteNoiseDisturbance(force_std_n=(0.05, 0.05, 0.05), torque_std_nm=(1e-4, 1e-4, 1e-4))
    plant = Plant(params, 0.001, np.random.default_rng(7), dist)
    # the load on the ground, the cable slack: a climb makes it taut and lifts the load mid-span
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 0.8 * params.cable_length_m), load_pos_enu_m=(0.0, 0.0, 0.0))
    return plant


def _snapshot(plant: Plant) -> tuple[object, ...]:
    s = plant.state
    assert plant.t_s == pytest.approx(N * 0.001, abs=1e-9)
    return (plant.kinematics[1:], s.cable_taut, s.load_on_ground, s.rotor_thrust_n,
            tuple(kind for _, kind in plant.event_log), plant.max_constraint_drift_m)


@pytest.mark.parametrize("disturbed", [False, True])
def test_wrench_steps_do_not_depend_on_how_they_are_cut(disturbed: bool) -> None:
    thrust = 1.3 * load_vehicle().m_total_kg * 9.81
    results = []
    for cut in (N, 1, 7):
        plant = _plant(disturbed)
        done = 0
        while done < N:
            k = min(cut, N - done)
            plant.step_wrench(thrust, (0.0, 1e-4, 0.0), k)
            done += k
        results.append(_snapshot(plant))
    assert results[0] == results[1] == results[2]
    assert results[0][4] and results[0][1]  # events inside the span; the cable taut at the end


@pytest.mark.parametrize("disturbed", [False, True])
def test_inner_loop_steps_do_not_depend_on_how_they_are_cut(disturbed: bool) -> None:
    results = []
    for cut in (N, 1, 7):
        plant = _plant(disturbed)
        inner = InnerLoopSim(plant)
        done = 0
        while done < N:
            k = min(cut, N - done)
            inner.step_attitude((0.999, 0.02, -0.03, 0.01), 0.75, k * plant.dt_s)
            done += k
        results.append((*_snapshot(plant), inner.last_rotor_cmd))
    assert results[0] == results[1] == results[2]
    assert results[0][4]  # events inside the span


@pytest.mark.parametrize("path", ["wrench", "inner_loop"])
def test_a_disturbance_taken_away_acts_no_more_however_it_is_taken(path: str) -> None:
    # the disturbance inputs are cleared before the next undisturbed step whether the disturbance
    # goes through set_disturbance(None) or the attribute is set to None
    push = ConstantDisturbance(force_enu_n=(0.8, -0.5, 0.3), torque_flu_nm=(2e-3, 0.0, -1e-3))
    thrust = 1.3 * load_vehicle().m_total_kg * 9.81

    def fly(plant: Plant, steps: int) -> None:
        if path == "wrench":
            plant.step_wrench(thrust, (0.0, 1e-4, 0.0), steps)
        else:
            InnerLoopSim(plant).step_attitude((0.999, 0.02, -0.03, 0.01), 0.75, steps * plant.dt_s)

    finals = {}
    for how in ("set_disturbance", "attribute", "kept"):
        plant = _plant(False)
        plant.set_disturbance(push)
        fly(plant, 300)
        if how == "set_disturbance":
            plant.set_disturbance(None)
        elif how == "attribute":
            plant.disturbance = None
        fly(plant, 300)
        finals[how] = plant.kinematics
    assert finals["set_disturbance"] == finals["attribute"]
    assert finals["kept"] != finals["attribute"]  # the push matters in the second span
