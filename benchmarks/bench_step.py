"""Cost of the mission step without its controller: the mode machine + the MAVLink boundary.

    python benchmarks/bench_step.py [--mission config/missions/paper_sim1.yaml] [--repeat 5]

One closed-loop run of the mission (dq, inner-loop path, so the attitude lead runs) is recorded:
the measured states fed to `MissionStep.step` and every command its controllers returned. The
recorded states are then replayed through a fresh `MissionStep` whose controllers hand back the
recorded commands in order (the machine is a function of the states it is fed, so it takes the
same mode sequence), which leaves exactly what `MissionStep.step` costs besides the controllers'
own `update`: guards, limits, trajectory sampling, Reference/ModeStep construction, the lead,
the thrust mapping and ENU/FLU → NED/FRD. Beside it, in the same run, the baseline: the physics
alone (plant + PX4-like inner loop held at hover) for the same number of control steps, and the
real controllers' `update` over the same recorded inputs. Figures: µs per control step (best of
`--repeat` interleaved rounds) and the ratios step / physics and step / controller.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"


class _Replay:
    """A controller that returns recorded commands in order (see the module docstring)."""

    def __init__(self, name: str, commands: list[Any]) -> None:
        self.name = name
        self.commands = commands
        self.i = 0

    def reset(self) -> None:
        pass

    def update(self, state: Any, ref: Any) -> Any:
        cmd = self.commands[self.i]
        self.i += 1
        return cmd


def _record(mission: Any, kind: str) -> tuple[list[Any], dict[str, list[Any]], dict[str, list[Any]], Any]:
    """States into the step, (state, ref) into each controller and its commands, lead gains."""
    from companion.offline.simulate import build_closed_loop, cargo_state_from_kinematics, run_generators

    built = build_closed_loop(mission, controller=kind, plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path="inner_loop")
    stepper, plant, act = built.stepper, built.plant, built.actuator
    cs = stepper.machine.controllers
    inputs: dict[str, list[Any]] = {"pose": [], "load": []}
    outputs: dict[str, list[Any]] = {"pose": [], "load": []}
    for which in ("pose", "load"):
        c = getattr(cs, which)
        update = c.update

        def rec(state: Any, ref: Any, _u: Callable[..., Any] = update, _w: str = which) -> Any:
            out = _u(state, ref)
            inputs[_w].append((state, ref))
            outputs[_w].append(out)
            return out

        c.update = rec
    states = []
    for _ in range(round(built.max_time_s / built.control_dt_s)):
        s = cargo_state_from_kinematics(plant.kinematics)
        states.append(s)
        out = stepper.step(s)
        if out.mode_step.done:
            break
        act.apply(out, built.control_dt_s)
    return states, inputs, outputs, stepper.lead_gains


def _replay_once(mission: Any, kind: str, states: list[Any], outputs: dict[str, list[Any]],
                 lead_gains: Any) -> tuple[float, list[Any]]:
    from companion.control.base import ControllerSet
    from companion.flight.modes import ModeMachine
    from companion.flight.step import MissionStep, thrust_mapper

    cs = ControllerSet(kind, _Replay("pose", outputs["pose"]), _Replay("load", outputs["load"]))
    stepper = MissionStep(ModeMachine(mission, cs, mission.params), thrust_mapper(mission),
                          rate_ff="lead", lead_gains=lead_gains)
    step = stepper.step
    t0 = time.perf_counter()
    for s in states:
        step(s)
    return time.perf_counter() - t0, stepper.machine.transitions


def _controllers_once(mission: Any, kind: str, inputs: dict[str, list[Any]]) -> float:
    from companion.flight.step import build_machine

    cs = build_machine(mission, kind).controllers
    wall = 0.0
    for which in ("pose", "load"):
        c = getattr(cs, which)
        update = c.update
        t0 = time.perf_counter()
        for s, r in inputs[which]:
            update(s, r)
        wall += time.perf_counter() - t0
    return wall


def _physics_once(mission: Any, n: int) -> float:
    from sitl_sim.plant.inner_loop import InnerLoopSim, ThrustCurve
    from sitl_sim.plant.physics import Plant

    vp = mission.vehicle
    plant = Plant(vp, mission.sim.dt_s)
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 1.0 + vp.cable_length_m), load_pos_enu_m=(0.0, 0.0, 1.0))
    control_dt = 1.0 / mission.sim.control_rate_hz
    inner = InnerLoopSim(plant)
    u = ThrustCurve(vp).newton_to_norm(vp.m_total_kg * vp.g_m_s2)
    t0 = time.perf_counter()
    for _ in range(n):
        inner.step_attitude((1.0, 0.0, 0.0, 0.0), u, control_dt)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--controller", default="dq")
    ap.add_argument("--repeat", type=int, default=7, help="best of N for each figure")
    args = ap.parse_args(argv if argv is not None else [])

    from companion.mission.load import load_mission

    mission = load_mission(args.mission)
    kind = args.controller
    _record(mission, kind)  # warm-up: numba kernels, imports
    states, inputs, outputs, gains = _record(mission, kind)
    n = len(states)
    _physics_once(mission, 10)
    # interleaved rounds, the least disturbed of each figure: the machine's load changes by the second
    step_s = ctrl_s = phys_s = float("inf")
    trs: list[Any] = []
    for _ in range(args.repeat):
        wall, trs = _replay_once(mission, kind, states, outputs, gains)
        step_s = min(step_s, wall)
        ctrl_s = min(ctrl_s, _controllers_once(mission, kind, inputs))
        phys_s = min(phys_s, _physics_once(mission, n))
    us = 1e6 / n
    modes = " → ".join([trs[0].from_mode] + [t.to_mode for t in trs]) if trs else "-"
    print(f"mission {mission.name}, {kind}, inner-loop path with the lead: {n} control steps, "
          f"{len(trs)} transitions ({modes})")
    print(f"mission step without its controller: {step_s * us:6.1f} µs/step; controllers' update "
          f"{ctrl_s * us:6.1f} µs/step; physics alone (plant + inner loop) {phys_s * us:6.1f} µs/step")
    print(f"ratios: step / physics = {step_s / phys_s:.3f}, step / controller = {step_s / ctrl_s:.3f}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
