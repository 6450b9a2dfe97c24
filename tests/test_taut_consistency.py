"""The simulator's taut-cable accelerations against the corrected taut equations.

The plant (sitl_sim.plant.physics) is written from Newton's laws for two bodies with a constraint
force. Here the corrected equations of the paper notes (NOTES.md) point 1 are written out
independently, with q_c the unit vector from the load to the UAV and F_uI the UAV's thrust force
in ENU:

    m (T̈_l + g e3)            = (q_c·F_uI + m_v l |q̇_c|²) q_c
    m_v l (q̈_c + |q̇_c|² q_c)  = (I − q_c q_cᵀ) F_uI
    t                          = (m_l / m)(q_c·F_uI + m_v l |q̇_c|²)
    T_v = T_l + l q_c,   J ω̇ = τ − ω × Jω

At random taut states and inputs both must agree to 1e-9; and so must companion.model.cargo's
`taut_accelerations`, which implements the same equations for the controllers.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.model.state import CargoParams
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.physics import Plant

P = load_vehicle()
M_V, M_L, L, G = P.m_v_kg, P.m_l_kg, P.cable_length_m, P.g_m_s2
M = M_V + M_L
J = np.array(P.inertia_diag_kg_m2)
E3 = np.array([0.0, 0.0, 1.0])


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _corrected(q_c: np.ndarray, dq_c: np.ndarray, f_ui: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    w2 = float(dq_c @ dq_c)
    along = float(q_c @ f_ui) + M_V * L * w2
    acc_l = along * q_c / M - G * E3
    ddq_c = (f_ui - float(q_c @ f_ui) * q_c) / (M_V * L) - w2 * q_c
    tension = M_L / M * along
    return acc_l, ddq_c, tension


def _random_cases(n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q_c = rng.normal(size=3)
        q_c /= np.linalg.norm(q_c)
        if q_c[2] < -0.5:
            continue
        dq_c = rng.normal(size=3) * rng.uniform(0.0, 5.0)
        dq_c -= (dq_c @ q_c) * q_c  # tangent to the sphere
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        omega = rng.normal(size=3) * 3.0
        thrust = rng.uniform(0.0, 2.5) * M * G
        torque = rng.normal(size=3) * 0.05
        f_ui = thrust * _rot(quat) @ E3
        _, _, tension = _corrected(q_c, dq_c, f_ui)
        if tension < 1e-3:  # the cable would go slack: not a taut case
            continue
        load = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(2, 10)])
        vel_l = rng.normal(size=3)
        out.append((q_c, dq_c, quat, omega, thrust, torque, f_ui, load, vel_l))
    return out


@pytest.mark.parametrize("case", range(40))
def test_plant_accelerations_equal_the_corrected_taut_equations(case: int) -> None:
    q_c, dq_c, quat, omega, thrust, torque, f_ui, load, vel_l = _random_cases(40, seed=11)[case]
    plant = Plant(P)
    plant.set_state(uav_pos_enu_m=load + L * q_c, load_pos_enu_m=load, uav_quat_wxyz=quat,
                    uav_vel_enu_m_s=vel_l + L * dq_c, uav_omega_flu_rad_s=omega, load_vel_enu_m_s=vel_l)
    acc_v_sim, acc_l_sim, domega_sim, tension_sim, taut = plant.wrench_accelerations(thrust, torque)
    assert taut
    acc_l, ddq_c, tension = _corrected(q_c, dq_c, f_ui)
    acc_v = acc_l + L * ddq_c
    assert_allclose(acc_l_sim, acc_l, atol=1e-9)
    assert_allclose(acc_v_sim, acc_v, atol=1e-9)
    assert tension_sim == pytest.approx(tension, abs=1e-9)
    assert_allclose(domega_sim, (torque - np.cross(omega, J * omega)) / J, atol=1e-9)


def test_a_pushing_input_makes_the_cable_slack() -> None:
    """Thrust straight down the cable towards the load: the tension would be negative, so the
    plant reports the cable slack and both bodies accelerate freely."""
    plant = Plant(P)
    # flipped UAV (body z down), thrust 2 m_v g: the free UAV would accelerate down at 3 g
    plant.set_state(uav_pos_enu_m=(0, 0, 5 + L), load_pos_enu_m=(0, 0, 5), uav_quat_wxyz=(0, 1, 0, 0))
    acc_v, acc_l, _, tension, taut = plant.wrench_accelerations(2 * M_V * G, (0, 0, 0))
    assert not taut and tension == 0.0
    assert_allclose(acc_v, (0, 0, -3 * G), atol=1e-12)
    assert_allclose(acc_l, (0, 0, -G), atol=1e-12)
    assert plant.state.cable_taut  # unchanged: the plant's own (zero) input keeps it taut


def test_companion_model_agrees_with_the_plant() -> None:
    from companion.model import cargo as model
    params = CargoParams(m_v_kg=M_V, m_l_kg=M_L, cable_length_m=L, inertia_diag_kg_m2=P.inertia_diag_kg_m2,
                         g_m_s2=G)
    for q_c, dq_c, quat, omega, thrust, torque, f_ui, load, vel_l in _random_cases(40, seed=12):
        plant = Plant(P)
        plant.set_state(uav_pos_enu_m=load + L * q_c, load_pos_enu_m=load, uav_quat_wxyz=quat,
                        uav_vel_enu_m_s=vel_l + L * dq_c, uav_omega_flu_rad_s=omega, load_vel_enu_m_s=vel_l)
        acc_v_sim, acc_l_sim, _, tension_sim, taut = plant.wrench_accelerations(thrust, torque)
        assert taut
        acc_l, ddq_c, tension = model.taut_accelerations(params, tuple(q_c), tuple(dq_c), tuple(f_ui))
        assert_allclose(acc_l_sim, acc_l, atol=1e-9)
        assert_allclose(acc_v_sim, np.array(acc_l) + L * np.array(ddq_c), atol=1e-9)
        assert tension_sim == pytest.approx(tension, abs=1e-9)
