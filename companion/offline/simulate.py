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
  of the controller's Command (the boundary's setpoint is made and logged but not flown).

Measurements: a `CargoState` built from the plant state, with optional white noise drawn from
a Generator spawned from `seed`. Everything random comes from `numpy.random.SeedSequence(seed)`,
so one seed gives one run, bit for bit.

With `out_dir`, the run is logged by `companion.logs.runlog.RunLog` (run.csv at the control rate,
summary.json, and the PNG figures of `companion.logs.plots` unless `plots=False`). The log is closed
in `finally`: an exception or Ctrl-C still leaves a closed CSV and a summary with
`completed: false` and the reason. No printing (`logging` only).

`run_loop(...)` is the loop itself, over small protocols (`Stepper`, `Actuator`, measure
callable), so it can be exercised without the real plant.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from companion.algebra import frames
from companion.algebra.quaternion import Quaternion
from companion.errors import CargoDqError
from companion.flight.mode_state import Transition
from companion.flight.modes import ModeStep
from companion.flight.preflight import preflight_message, preflight_problems, preflight_warnings
from companion.flight.step import MissionStep, StepOutput, build_machine, thrust_mapper
from companion.link.boundary import TYPEMASK_IGNORE_ATTITUDE
from companion.logs.runlog import RunLog, compute_summary, make_row
from companion.mission.schema import Mission, MissionError
from companion.model.state import CargoState

if TYPE_CHECKING:  # the plant (numba) is imported only when a simulation runs
    from sitl_sim.plant.physics import PlantState

log = logging.getLogger(__name__)

AttitudePath = Literal["inner_loop", "torque"]
ATTITUDE_PATHS: tuple[str, ...] = ("inner_loop", "torque")

# a run is declared diverged (and stopped) beyond these
DIVERGED_DIST_M = 1000.0
DIVERGED_SPEED_M_S = 200.0


class SimulationError(CargoDqError):
    """A simulation that cannot be set up (bad option, inconsistent mission); one line."""


@dataclass(frozen=True, slots=True)
class MeasurementNoise:
    """Standard deviations of white measurement noise added to the plant state (0 = exact)."""

    pos_m: float = 0.0
    vel_m_s: float = 0.0
    att_rad: float = 0.0
    omega_rad_s: float = 0.0

    @property
    def enabled(self) -> bool:
        return any(x > 0.0 for x in (self.pos_m, self.vel_m_s, self.att_rad, self.omega_rad_s))


@dataclass
class SimResult:
    """What `simulate` returns: the summary (as written to summary.json), the rows logged at
    the control rate (`companion.logs.runlog.COLUMNS`), the transitions and the output directory."""

    summary: dict[str, Any]
    rows: list[dict[str, Any]] = field(repr=False)
    transitions: list[Transition]
    out_dir: Path | None = None
    figures: list[Path] = field(default_factory=list)

    @property
    def completed(self) -> bool:
        return bool(self.summary.get("completed"))


class Stepper(Protocol):
    """The mission step (`companion.flight.step.MissionStep`, or a stand-in in tests)."""

    def step(self, state: CargoState) -> StepOutput: ...


class Actuator(Protocol):
    """Applies one step's output for one control period and advances the plant."""

    def apply(self, out: StepOutput, duration_s: float) -> None: ...


# ---------------------------------------------------------------------------------------------
# measurement


def _vec3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _quat(v: Any) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


def cargo_state_from_plant(ps: PlantState, t_s: float | None = None) -> CargoState:
    """The exact `CargoState` of a plant state (at `t_s` if given, else the plant's time)."""
    return CargoState(
        t_s=float(ps.t_s if t_s is None else t_s),
        uav_pos_enu_m=_vec3(ps.uav_pos_enu_m),
        uav_vel_enu_m_s=_vec3(ps.uav_vel_enu_m_s),
        uav_quat_wxyz=_quat(ps.uav_quat_wxyz),
        uav_omega_flu_rad_s=_vec3(ps.uav_omega_flu_rad_s),
        load_pos_enu_m=_vec3(ps.load_pos_enu_m),
        load_vel_enu_m_s=_vec3(ps.load_vel_enu_m_s),
    )


def cargo_state_from_kinematics(k: tuple[float, ...]) -> CargoState:
    """The exact `CargoState` of `Plant.kinematics` (the same numbers as `cargo_state_from_plant`
    of `Plant.state`, without the plant's derivative evaluation: the per-step measurement)."""
    return CargoState(
        t_s=k[0],
        uav_pos_enu_m=(k[1], k[2], k[3]),
        uav_vel_enu_m_s=(k[4], k[5], k[6]),
        uav_quat_wxyz=(k[7], k[8], k[9], k[10]),
        uav_omega_flu_rad_s=(k[11], k[12], k[13]),
        load_pos_enu_m=(k[14], k[15], k[16]),
        load_vel_enu_m_s=(k[17], k[18], k[19]),
    )


def add_noise(s: CargoState, noise: MeasurementNoise, rng: np.random.Generator) -> CargoState:
    """`s` with white Gaussian noise; the attitude is perturbed by a small random rotation."""
    if not noise.enabled:
        return s

    def jitter(v: tuple[float, float, float], sd: float) -> tuple[float, float, float]:
        if sd <= 0.0:
            return v
        d = rng.normal(0.0, sd, 3)
        return (v[0] + float(d[0]), v[1] + float(d[1]), v[2] + float(d[2]))

    q = s.uav_quat_wxyz
    if noise.att_rad > 0.0:
        rv = rng.normal(0.0, noise.att_rad, 3)
        ang = float(np.linalg.norm(rv))
        if ang > 0.0:
            ax = rv / ang
            h = 0.5 * ang
            dq = Quaternion(math.cos(h), *(float(a) * math.sin(h) for a in ax))
            q = (Quaternion.from_seq(q) * dq).as_tuple()
    return CargoState(
        t_s=s.t_s,
        uav_pos_enu_m=jitter(s.uav_pos_enu_m, noise.pos_m),
        uav_vel_enu_m_s=jitter(s.uav_vel_enu_m_s, noise.vel_m_s),
        uav_quat_wxyz=q,
        uav_omega_flu_rad_s=jitter(s.uav_omega_flu_rad_s, noise.omega_rad_s),
        load_pos_enu_m=jitter(s.load_pos_enu_m, noise.pos_m),
        load_vel_enu_m_s=jitter(s.load_vel_enu_m_s, noise.vel_m_s),
    )


def _diverged(s: CargoState) -> str | None:
    """A reason when the state is non-finite or absurd (NaN spreads through the coupled dynamics
    within a step, so the UAV position/velocity, its attitude and the load position suffice)."""
    up, uv, q, lp = s.uav_pos_enu_m, s.uav_vel_enu_m_s, s.uav_quat_wxyz, s.load_pos_enu_m
    if not math.isfinite(up[0] + up[1] + up[2] + uv[0] + uv[1] + uv[2] + q[0] + q[1] + q[2] + q[3]
                         + lp[0] + lp[1] + lp[2]):
        return "diverged: non-finite state"
    if max(abs(up[0]), abs(up[1]), abs(up[2])) > DIVERGED_DIST_M:
        return f"diverged: UAV more than {DIVERGED_DIST_M:g} m away"
    if max(abs(uv[0]), abs(uv[1]), abs(uv[2])) > DIVERGED_SPEED_M_S:
        return f"diverged: UAV faster than {DIVERGED_SPEED_M_S:g} m/s"
    return None


# ---------------------------------------------------------------------------------------------
# actuators


class InnerLoopActuator:
    """The SET_ATTITUDE_TARGET fields into the stand-in of PX4's inner loop (the flight path),
    read as sitl_sim's MAVLink handler reads them: NED/FRD → ENU/FLU, thrust as sent, no body
    rates beside a quaternion (PX4 ignores them)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def apply(self, out: StepOutput, duration_s: float) -> None:
        sp = out.setpoint
        if sp.type_mask & TYPEMASK_IGNORE_ATTITUDE:
            raise SimulationError("the mission step sent a rates-only setpoint: not flown offline")
        q_enu_flu = frames.quat_ned_frd_to_enu_flu(sp.quat_ned_frd_wxyz)
        self.inner.step_attitude(q_enu_flu, sp.thrust_norm, duration_s)


class TorqueActuator:
    """The paper's torque-level path: collective thrust + body torque straight into the plant."""

    def __init__(self, plant: Any, physics_dt_s: float) -> None:
        self.plant = plant
        self.physics_dt_s = physics_dt_s

    def apply(self, out: StepOutput, duration_s: float) -> None:
        n = max(1, round(duration_s / self.physics_dt_s))
        cmd = out.mode_step.command
        self.plant.step_wrench(cmd.thrust_n, cmd.torque_flu_nm, n)


# ---------------------------------------------------------------------------------------------
# the loop


@dataclass
class LoopOutcome:
    completed: bool
    reason: str
    rows: list[dict[str, Any]]
    transitions: list[Transition]
    t_end_s: float


RowFn = Callable[[float, str, CargoState, ModeStep], dict[str, Any] | None]


def run_loop(
    stepper: Stepper,
    actuator: Actuator,
    measure: Callable[[], CargoState],
    *,
    control_dt_s: float,
    max_time_s: float,
    runlog: RunLog | None = None,
    g_m_s2: float = 9.81,
    row_extra: Callable[[], dict[str, Any]] | None = None,
    stop_after_mode: str | None = None,
    stop_on_abort: bool = False,
    row_fn: RowFn | None = None,
    stop_request: Callable[[], str | None] | None = None,
) -> LoopOutcome:
    """Measure → mission step → actuate, every `control_dt_s`, until the machine says done,
    the state diverges or `max_time_s` of simulated time pass. With `stop_after_mode`, the run
    also ends (completed unless the machine has aborted) at the first step after that mode is
    left; with `stop_on_abort`, at the first step where the machine reports an abort (not
    completed, the abort's reason). `row_fn(t_s, mode, state, step)` replaces `make_row`
    (returning None skips the row; Monte Carlo keeps only what its metrics need). Rows go to
    `runlog` when given (and are returned). `stop_request()` is asked before every step; a
    reason it returns ends the run there, not completed (how the CLI turns Ctrl-C / SIGTERM into
    a clean stop at a step boundary).
    Exceptions propagate; the caller closes the log."""
    rows: list[dict[str, Any]] = runlog.rows if runlog is not None and runlog.keep_rows else []
    transitions: list[Transition] = []
    seen_stop_mode = False
    n_max = math.ceil(max_time_s / control_dt_s) + 1
    t_s = 0.0
    for _ in range(n_max):
        if stop_request is not None:
            why = stop_request()
            if why:
                return LoopOutcome(False, why, rows, transitions, t_s)
        state = measure()
        t_s = state.t_s
        div = _diverged(state)
        if div is not None:
            return LoopOutcome(False, f"{div} at t={t_s:.2f} s", rows, transitions, t_s)
        out = stepper.step(state)
        step = out.mode_step
        for tr in out.transitions:
            transitions.append(tr)
            if runlog is not None:
                runlog.transition(tr)
        mode = step.mode
        if stop_on_abort and step.aborted:
            why = next((tr.reason for tr in reversed(transitions) if "abort" in tr.reason), "")
            why = why or str(step.reason)
            return LoopOutcome(False, f"aborted: {why}", rows, transitions, t_s)
        if stop_after_mode is not None:
            if mode == stop_after_mode:
                seen_stop_mode = True
            elif seen_stop_mode:
                aborted = step.aborted
                reason = f"left {stop_after_mode} for {mode}" + (f" ({step.reason})" if aborted else "")
                return LoopOutcome(not aborted, reason, rows, transitions, t_s)
        if row_fn is not None:
            row = row_fn(t_s, mode, state, step)
        else:
            row = make_row(t_s, mode, state, step.reference, step.command, g_m_s2=g_m_s2,
                           extra=row_extra() if row_extra is not None else None)
        if row is None:
            pass
        elif runlog is not None:
            runlog.write_row(row)
        else:
            rows.append(row)
        if step.done:
            reason = step.reason or ("aborted" if step.aborted else "completed")
            return LoopOutcome(not step.aborted, reason, rows, transitions, t_s)
        actuator.apply(out, control_dt_s)
    return LoopOutcome(False, f"timeout: not done after {max_time_s:g} s", rows, transitions, t_s)


# ---------------------------------------------------------------------------------------------
# simulate: build the real pieces from a mission and run the loop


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


def mission_vehicle(mission: Mission) -> Any:
    """The plant's nominal `VehicleParams` of a mission."""
    return mission.vehicle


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
    vp = plant_params if plant_params is not None else mission_vehicle(mission)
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
    stepper = MissionStep(machine, thrust_mapper(mission), rate_ff="lead", lead_gains=lead_gains)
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
    row_fn: RowFn | None = None,
    stop_request: Callable[[], str | None] | None = None,
) -> SimResult:
    """Fly `mission` offline; see the module docstring. `controller` overrides the mission's
    ("dq" or "geometric"); `plant_params` replaces the plant's `VehicleParams` (the controller
    keeps the mission's nominal values); `disturbance` is handed to the plant; `seed` None takes
    the mission's `sim.seed`; `attitude_path`
    None takes the mission's (`sim.attitude_path`); `physics_dt_s` overrides the mission's
    physics step (`sim.dt_s`; it must divide the control period); `max_time_s` overrides
    `sim.duration_max_s`; `stop_after_mode` ends the run once that mode is left (Monte Carlo
    stops after Track); `stop_on_abort` ends it at the first abort (Monte Carlo: a failed run
    need not fly its hover-and-land); `row_fn` replaces the standard row and `stop_request`
    can end the run cleanly (see `run_loop`)."""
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
    runlog = RunLog(out_dir, meta=meta) if out_dir is not None else None
    outcome: LoopOutcome | None = None
    summary: dict[str, Any] | None = None
    figures: list[Path] = []
    completed, reason = False, "not started"
    try:
        outcome = run_loop(built.stepper, built.actuator, measure, control_dt_s=built.control_dt_s,
                           max_time_s=limit, runlog=runlog, g_m_s2=built.g_m_s2,
                           stop_after_mode=stop_after_mode, stop_on_abort=stop_on_abort,
                           row_fn=row_fn, stop_request=stop_request)
        completed, reason = outcome.completed, outcome.reason
    except KeyboardInterrupt:
        reason = "interrupted"
        raise
    except BaseException as exc:
        reason = f"error: {type(exc).__name__}: {exc}"
        raise
    finally:
        rows = runlog.rows if runlog is not None else (outcome.rows if outcome else [])
        trs = runlog.transitions if runlog is not None else (outcome.transitions if outcome else [])
        wall = time.perf_counter() - wall0
        t_end = outcome.t_end_s if outcome is not None else None
        summary = compute_summary(rows, trs, completed=completed, reason=reason, wall_time_s=wall,
                                  t_start_s=0.0 if rows else None, t_end_s=t_end, extra=extra,
                                  controller=built.controller_name, mission_name=built.mission_name,
                                  seed=seed)
        if runlog is not None:
            runlog.close(summary)
            if plots and rows:
                try:
                    from companion.logs.plots import plot_run

                    figures = plot_run(runlog.out_dir, title=f"{built.mission_name}, {built.controller_name}")
                except Exception as exc:  # figures are a by-product: never lose the run over them
                    log.warning("plots failed: %s", exc)
    return SimResult(summary=summary, rows=rows, transitions=list(trs),
                     out_dir=Path(out_dir) if out_dir is not None else None, figures=figures)
