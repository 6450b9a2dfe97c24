"""The offline closed loop: sitl_sim physics + the one mission step, in one process.

`simulate(mission, controller, seed, attitude_path, ...)` flies a mission deterministically:
the plant (`sitl_sim.plant.physics.Plant`) advances at its physics step; the mission step
(`companion.flight.step.MissionStep`: mode machine → controller → MAVLink boundary), the very
code `companion fly` runs, is taken at the mission's control rate (`sim.control_rate_hz`). Only
where the state comes from (the plant, optionally with noise) and where the setpoint goes differ:

- `attitude_path="inner_loop"` (default): the SET_ATTITUDE_TARGET fields the boundary made
  (normalised thrust from `boundary.ThrustMapper`, the attitude with the rate feed-forward led
  into it by `boundary.SetpointRateLead` with the stand-in's MC_*_P) go to a stand-in of PX4's
  inner loop (`InnerLoopSim`: attitude P → rate PID → mixer → motors), converted back from
  NED/FRD as the simulator's MAVLink handler does; as PX4, body rates beside a quaternion are
  ignored;
- `attitude_path="torque"`: the paper's own torque-level law, `Plant.step_wrench(thrust, torque)`
  of the controller's Command (no MAVLink setpoint is made: `MissionStep(wire=False)`).

Measurements: a `CargoState` built from the plant state, with optional white noise drawn from
a Generator spawned from `seed`. Everything random comes from `numpy.random.SeedSequence(seed)`,
so one seed gives one run, bit for bit.

With `out_dir`, the run is logged by `companion.logs.runlog.RunLog` (run.csv at the control rate,
summary.json, and the PNG figures of `companion.logs.plots` unless `plots=False`). The log is closed
in `finally`: an exception or Ctrl-C still leaves a closed CSV and a summary with
`completed: false` and the reason. No printing (`logging` only).

The pieces live beside it: `offline.measure` (plant state → CargoState, noise, divergence),
`offline.loop` (`run_loop`, the loop over small protocols), `offline.closed_loop` (the plant,
inner loop, actuators and mission step built from a mission).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.flight.mode_state import Transition
from companion.flight.preflight import preflight_message, preflight_problems, preflight_warnings
from companion.logs.columns import RunColumns
from companion.logs.runlog import RunLog
from companion.logs.summary import Rows, compute_summary
from companion.mission.schema import ATTITUDE_PATHS, Mission
from companion.model.state import CargoState
from companion.offline.closed_loop import ClosedLoop, SimulationError, build_closed_loop, run_generators
from companion.offline.loop import LoopOutcome, RowFn, run_loop
from companion.offline.measure import (
    MeasurementNoise,
    add_noise,
    cargo_state_from_kinematics,
    cargo_state_from_plant,
)
from companion.offline.span import CompiledSpans

log = logging.getLogger(__name__)


@dataclass
class SimResult:
    """What `simulate` returns: the summary (as written to summary.json), the rows logged at
    the control rate as columns (`columns`, of `companion.logs.columns.COLUMNS`; `rows` gives
    them as dicts, or a `row_fn`'s rows), the transitions and the output directory."""

    summary: dict[str, Any]
    columns: RunColumns = field(repr=False)
    custom_rows: list[dict[str, Any]] = field(repr=False)
    transitions: list[Transition]
    out_dir: Path | None = None
    figures: list[Path] = field(default_factory=list)
    _dicts: list[dict[str, Any]] | None = field(default=None, repr=False)

    @property
    def completed(self) -> bool:
        return bool(self.summary.get("completed"))

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The rows as dicts (`make_row`'s, made once when asked), or the row_fn's rows."""
        if self.custom_rows or not len(self.columns):
            return self.custom_rows
        if self._dicts is None:
            self._dicts = self.columns.as_dicts()
        return self._dicts


def _preflight(mission: Mission, built: ClosedLoop) -> None:
    """fly's pre-flight checks on the first state (companion.flight.preflight): a mission fly
    refuses, simulate refuses with the same line."""
    state = cargo_state_from_plant(built.plant.state)
    problems, _ = preflight_problems(state, mission, built.stepper.mapper)
    if problems:
        raise SimulationError(preflight_message(problems))
    for warning in preflight_warnings(state, mission):
        log.warning("pre-flight warning: %s", warning)


def simulate(
    mission: Mission,
    controller: str | None = None,
    seed: int | None = None,
    attitude_path: str | None = None,
    plant_params: Any | None = None,
    disturbance: Any = None,
    out_dir: Path | str | None = None,
    *,
    plots: bool = True,
    measurement_noise: MeasurementNoise | None = None,
    max_time_s: float | None = None,
    physics_dt_s: float | None = None,
    stop_after_mode: str | None = None,
    stop_on_abort: bool = False,
    keep_mode: str | None = None,
    row_fn: RowFn | None = None,
    stop_request: Callable[[], str | None] | None = None,
    spans: bool = True,
) -> SimResult:
    """Fly `mission` offline; see the module docstring. `controller` overrides the mission's
    ("dq" or "geometric"); `plant_params` replaces the plant's `VehicleParams` (the controller
    keeps the mission's nominal values); `disturbance` is handed to the plant; `seed` None takes
    the mission's `sim.seed`; `attitude_path`
    None takes the mission's (`sim.attitude_path`); `physics_dt_s` overrides the mission's
    physics step (`sim.dt_s`; it must divide the control period); `max_time_s` overrides
    `sim.duration_max_s`; `stop_after_mode` ends the run once that mode is left (Monte Carlo
    stops after Track); `stop_on_abort` ends it at the first abort (Monte Carlo: a failed run
    need not fly its hover-and-land); `keep_mode` keeps only that mode's rows (Monte Carlo:
    Track; not with `out_dir`), `row_fn` replaces the standard row and `stop_request` can end
    the run cleanly (see `run_loop`). `spans` False flies every step in Python (the compiled
    spans of companion.offline.span give the same flight; the tests compare the two)."""
    if attitude_path is not None and attitude_path not in ATTITUDE_PATHS:
        raise SimulationError(
            f"expected one of {', '.join(ATTITUDE_PATHS)}, got {attitude_path!r}", field="attitude_path"
        )
    if attitude_path is None:
        attitude_path = mission.sim.attitude_path
    if seed is None:
        seed = int(mission.sim.seed)
    wall0 = time.perf_counter()
    rngs = run_generators(seed)
    built = build_closed_loop(mission, controller=controller, plant_params=plant_params,
                              disturbance=disturbance, rng=rngs["plant"], attitude_path=attitude_path,
                              physics_dt_s=physics_dt_s)
    _preflight(mission, built)
    noise = measurement_noise or MeasurementNoise()
    noise_rng = rngs["noise"]

    plant = built.plant
    if noise.enabled:
        def measure() -> CargoState:
            return add_noise(cargo_state_from_kinematics(plant.kinematics), noise, noise_rng)
    else:
        def measure() -> CargoState:
            return cargo_state_from_kinematics(plant.kinematics)

    meta = {
        "controller": built.controller_name,
        "mission_name": built.mission_name,
        "seed": seed,
    }
    extra = {
        "attitude_path": attitude_path,
        "control_rate_hz": 1.0 / built.control_dt_s,
        "physics_dt_s": built.physics_dt_s,
        "plant_params": built.plant_params_dict,
    }
    limit = max_time_s if max_time_s is not None else built.max_time_s
    if out_dir is not None and keep_mode is not None:
        raise SimulationError("keep_mode keeps part of the rows: not with a run log", field="keep_mode")
    runlog = RunLog(out_dir, meta=meta, g_m_s2=built.g_m_s2) if out_dir is not None else None
    outcome: LoopOutcome | None = None
    summary: dict[str, Any] | None = None
    figures: list[Path] = []
    completed, reason = False, "not started"
    try:
        outcome = run_loop(built.stepper, built.actuator, measure, control_dt_s=built.control_dt_s,
                           max_time_s=limit, runlog=runlog, g_m_s2=built.g_m_s2, keep_mode=keep_mode,
                           stop_after_mode=stop_after_mode, stop_on_abort=stop_on_abort,
                           row_fn=row_fn, stop_request=stop_request,
                           spans=CompiledSpans.for_loop(built) if spans and not noise.enabled else None)
        completed, reason = outcome.completed, outcome.reason
    except KeyboardInterrupt:
        reason = "interrupted"
        raise
    except BaseException as exc:
        reason = f"error: {type(exc).__name__}: {exc}"
        raise
    finally:
        columns = runlog.table if runlog is not None else (outcome.columns if outcome else RunColumns())
        custom = outcome.custom_rows if outcome is not None else []
        rows: Rows = custom if row_fn is not None else columns
        trs = runlog.transitions if runlog is not None else (outcome.transitions if outcome else [])
        wall = time.perf_counter() - wall0
        t_end = outcome.t_end_s if outcome is not None else None
        summary = compute_summary(rows, trs, completed=completed, reason=reason, wall_time_s=wall,
                                  t_start_s=0.0 if len(rows) else None, t_end_s=t_end, extra=extra,
                                  controller=built.controller_name, mission_name=built.mission_name,
                                  seed=seed)
        if runlog is not None:
            runlog.close(summary)
            if plots and len(rows):
                try:
                    from companion.logs.plots import plot_run

                    figures = plot_run(runlog.out_dir, title=f"{built.mission_name}, {built.controller_name}")
                except Exception as exc:  # figures are a by-product: never lose the run over them
                    log.warning("plots failed: %s", exc)
    return SimResult(summary=summary, columns=columns, custom_rows=custom, transitions=list(trs),
                     out_dir=Path(out_dir) if out_dir is not None else None, figures=figures)
