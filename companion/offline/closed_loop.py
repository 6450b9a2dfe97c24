"""The real pieces of one offline run, built from a mission: the plant, the stand-in of PX4's
inner loop or the torque path, and the mission step (`build_closed_loop` → `ClosedLoop`), and
the named random generators of a run (`run_generators`).

The actuators hand a step's output to the plant for one control period:
- `InnerLoopActuator`: the SET_ATTITUDE_TARGET fields into the stand-in inner loop, read as
  sitl_sim's MAVLink handler reads them (NED/FRD → ENU/FLU, thrust as sent, no body rates beside a
  quaternion);
- `TorqueActuator`: the paper's torque-level path, the controller's thrust and torque straight
  into the plant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.errors import CargoDqError
from companion.flight.step import MissionStep, StepOutput, build_machine, thrust_mapper
from companion.link import boundary
from companion.link.boundary import TYPEMASK_IGNORE_ATTITUDE
from companion.mission.schema import Mission, MissionError
from companion.offline.loop import Actuator


class SimulationError(CargoDqError):
    """A simulation that cannot be set up (bad option, inconsistent mission); one line."""


class InnerLoopActuator:
    """The SET_ATTITUDE_TARGET fields into the stand-in of PX4's inner loop (the flight path),
    read as sitl_sim's MAVLink handler reads them: NED/FRD → ENU/FLU, thrust as sent, no body
    rates beside a quaternion (PX4 ignores them)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def apply(self, out: StepOutput, duration_s: float) -> None:
        sp = out.setpoint
        if sp is None:
            raise SimulationError("the mission step made no setpoint (built without the wire)")
        if sp.type_mask & TYPEMASK_IGNORE_ATTITUDE:
            raise SimulationError("the mission step sent a rates-only setpoint: not flown offline")
        q_enu_flu = boundary.quat_ned_frd_to_enu_flu(sp.quat_ned_frd_wxyz)
        self.inner.step_attitude(q_enu_flu, sp.thrust_norm, duration_s)


class TorqueActuator:
    """The paper's torque-level path: collective thrust + body torque straight into the plant."""

    def __init__(self, plant: Any, physics_dt_s: float) -> None:
        self.plant = plant
        self.physics_dt_s = physics_dt_s
        self._steps: tuple[float, int] = (-1.0, 0)  # (duration_s, physics steps) of the last call

    def apply(self, out: StepOutput, duration_s: float) -> None:
        last_s, n = self._steps
        if duration_s != last_s:  # the same control period every step: computed once
            n = max(1, round(duration_s / self.physics_dt_s))
            self._steps = (duration_s, n)
        cmd = out.mode_step.command
        self.plant.step_wrench(cmd.thrust_n, cmd.torque_flu_nm, n)

@dataclass
class ClosedLoop:
    """The real pieces of one offline run, built from a mission."""

    stepper: MissionStep
    plant: Any
    actuator: Actuator
    control_dt_s: float
    physics_dt_s: float
    max_time_s: float
    controller_name: str
    mission_name: str
    g_m_s2: float
    plant_params_dict: dict[str, Any]


def _vehicle_dict(vp: Any) -> dict[str, Any]:
    return {
        "m_v_kg": vp.m_v_kg,
        "m_l_kg": vp.m_l_kg,
        "cable_length_m": vp.cable_length_m,
        "inertia_diag_kg_m2": list(vp.inertia_diag_kg_m2),
    }


def build_closed_loop(
    mission: Mission,
    *,
    controller: str | None,
    plant_params: Any | None,
    disturbance: Any,
    rng: np.random.Generator,
    attitude_path: str,
    physics_dt_s: float | None = None,
) -> ClosedLoop:
    """Plant, the stand-in inner loop and the mission step for `mission` (see `simulate`).

    The mission step gets the mission's nominal `CargoParams` and thrust curve (as in flight);
    the plant gets `plant_params` (default: the mission's vehicle)."""
    from sitl_sim.plant.inner_loop import InnerLoopSim
    from sitl_sim.plant.physics import Plant

    kind = controller or mission.controller.type
    try:
        machine = build_machine(mission, kind)
    except MissionError as exc:
        raise SimulationError(exc.message, file=exc.file, field=exc.field) from None
    vp = plant_params if plant_params is not None else mission.vehicle
    dt = float(physics_dt_s if physics_dt_s is not None else mission.sim.dt_s)
    control_dt = 1.0 / float(mission.sim.control_rate_hz)
    n_sub = round(control_dt / dt)
    if n_sub < 1 or abs(n_sub * dt - control_dt) > 1e-9:
        raise SimulationError(f"physics step {dt:g} s does not divide the control period {control_dt:g} s")
    plant = Plant(vp, dt, rng, disturbance)
    sc = mission.scenario
    plant.set_state(uav_pos_enu_m=sc.uav_pos_enu_m, load_pos_enu_m=sc.load_pos_enu_m,
                    uav_quat_wxyz=sc.uav_quat_wxyz)
    actuator: Actuator
    # what fly reads from the autopilot by PARAM (MC_*_P), here from the stand-in it flies
    lead_gains: tuple[float, float, float] | None = None
    if attitude_path == "torque":
        actuator = TorqueActuator(plant, dt)
    else:
        inner = InnerLoopSim(plant)
        g = inner.gains
        lead_gains = (float(g.MC_ROLL_P), float(g.MC_PITCH_P), float(g.MC_YAW_P))
        actuator = InnerLoopActuator(inner)
    # the torque path flies the Command's thrust and torque: no attitude setpoint to make
    stepper = MissionStep(machine, thrust_mapper(mission), rate_ff="lead", lead_gains=lead_gains,
                          wire=attitude_path != "torque")
    return ClosedLoop(
        stepper=stepper,
        plant=plant,
        actuator=actuator,
        control_dt_s=control_dt,
        physics_dt_s=dt,
        max_time_s=float(mission.sim.duration_max_s),
        controller_name=kind,
        mission_name=mission.name,
        g_m_s2=float(mission.params.g_m_s2),
        plant_params_dict=_vehicle_dict(vp),
    )


def run_generators(seed: int) -> dict[str, np.random.Generator]:
    """The named generators of one run (plant, noise, disturbance, spare), all from `seed`."""
    names = ("plant", "noise", "disturbance", "spare")
    seqs = np.random.SeedSequence(seed).spawn(len(names))
    return {n: np.random.Generator(np.random.PCG64(s)) for n, s in zip(names, seqs)}
