"""The offline closed loop: sitl_sim physics + mode machine + controller in one process.

`simulate(mission, controller, seed, attitude_path, ...)` flies a mission deterministically:
the plant (`sitl_sim.plant.physics.Plant`) advances at its physics step; the mode machine
(`companion.flight.modes.ModeMachine`) and the controller it picks run at the mission's control rate.
The command reaches the plant the way it would in flight:

- `attitude_path="inner_loop"` (default): attitude + collective thrust setpoint, newtons
  normalised through the vehicle's thrust curve (`sitl_sim.plant.inner_loop.ThrustCurve`), into the
  PX4-like inner loop (`InnerLoopSim`: attitude P → rate PID → mixer → motors) — the same
  controller and mode code path as a real flight;
- `attitude_path="torque"`: the paper's own torque-level law, `Plant.step_wrench(thrust, torque)`.

Measurements: a `CargoState` built from the plant state, with optional white noise drawn from
a Generator spawned from `seed`. Everything random comes from `numpy.random.SeedSequence(seed)`,
so one seed gives one run, bit for bit.

With `out_dir`, the run is logged by `companion.logs.runlog.RunLog` (run.csv at the control rate,
summary.json, and the PNG figures of `companion.logs.plots` unless `plots=False`). The log is closed
in `finally`: an exception or Ctrl-C still leaves a closed CSV and a summary with
`completed: false` and the reason. No printing (`logging` only).

`run_loop(...)` is the loop itself, over small protocols (`ModeMachineLike`, `Actuator`,
measure callable), so it can be exercised without the real plant.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from companion.algebra.quaternion import Quaternion
from companion.logs.runlog import RunLog, TransitionRecord, compute_summary, make_row
from companion.model.state import CargoState, Command

log = logging.getLogger(__name__)

AttitudePath = Literal["inner_loop", "torque"]
ATTITUDE_PATHS: tuple[str, ...] = ("inner_loop", "torque")

# a run is declared diverged (and stopped) beyond these
DIVERGED_DIST_M = 1000.0
DIVERGED_SPEED_M_S = 200.0


class SimulationError(Exception):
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
    transitions: list[TransitionRecord]
    out_dir: Path | None = None
    figures: list[Path] = field(default_factory=list)

    @property
    def completed(self) -> bool:
        return bool(self.summary.get("completed"))


class ModeMachineLike(Protocol):
    transitions: Sequence[Any]

    def step(self, state: CargoState) -> Any: ...


class Actuator(Protocol):
    """Applies one command for one control period and advances the plant."""

    def apply(self, cmd: Command, duration_s: float) -> None: ...


# ---------------------------------------------------------------------------------------------
# measurement


def _vec3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _quat(v: Any) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


def cargo_state_from_plant(ps: Any, t_s: float | None = None) -> CargoState:
    """Exact `CargoState` from a plant state (fields uav_pos_enu_m, uav_vel_enu_m_s,
    uav_quat_wxyz, uav_omega_flu_rad_s, load_pos_enu_m, load_vel_enu_m_s, t_s)."""
    if t_s is None and hasattr(ps, "as_cargo_state"):
        return ps.as_cargo_state()
    return CargoState(
        t_s=float(ps.t_s if t_s is None else t_s),
        uav_pos_enu_m=_vec3(ps.uav_pos_enu_m),
        uav_vel_enu_m_s=_vec3(ps.uav_vel_enu_m_s),
        uav_quat_wxyz=_quat(ps.uav_quat_wxyz),
        uav_omega_flu_rad_s=_vec3(ps.uav_omega_flu_rad_s),
        load_pos_enu_m=_vec3(ps.load_pos_enu_m),
        load_vel_enu_m_s=_vec3(ps.load_vel_enu_m_s),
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
    """Attitude + normalised thrust into the PX4-like inner loop (the flight path)."""

    def __init__(self, inner: Any, newton_to_norm: Callable[[float], float]) -> None:
        self.inner = inner
        self.newton_to_norm = newton_to_norm

    def apply(self, cmd: Command, duration_s: float) -> None:
        thrust_norm = min(1.0, max(0.0, float(self.newton_to_norm(cmd.thrust_n))))
        self.inner.step_attitude(cmd.quat_wxyz, thrust_norm, duration_s, cmd.body_rate_ff_flu_rad_s)


class TorqueActuator:
    """The paper's torque-level path: collective thrust + body torque straight into the plant."""

    def __init__(self, plant: Any, physics_dt_s: float) -> None:
        self.plant = plant
        self.physics_dt_s = physics_dt_s

    def apply(self, cmd: Command, duration_s: float) -> None:
        n = max(1, round(duration_s / self.physics_dt_s))
        self.plant.step_wrench(cmd.thrust_n, cmd.torque_flu_nm, n)


# ---------------------------------------------------------------------------------------------
# the loop


@dataclass
class LoopOutcome:
    completed: bool
    reason: str
    rows: list[dict[str, Any]]
    transitions: list[TransitionRecord]
    t_end_s: float


def _mode_str(m: Any) -> str:
    v = getattr(m, "value", None)
    if isinstance(v, str):
        return v
    v = getattr(m, "name", None)
    return v if isinstance(v, str) else str(m)


def run_loop(
    machine: ModeMachineLike,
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
    row_fn: Callable[[float, str, CargoState, Any], dict[str, Any] | None] | None = None,
    stop_request: Callable[[], str | None] | None = None,
) -> LoopOutcome:
    """Measure → mode machine → actuate, every `control_dt_s`, until the machine says done,
    the state diverges or `max_time_s` of simulated time pass. With `stop_after_mode`, the run
    also ends (completed unless the machine has aborted) at the first step after that mode is
    left; with `stop_on_abort`, at the first step where the machine reports an abort (not
    completed, the abort's reason). `row_fn(t_s, mode, state, step)` replaces `make_row`
    (returning None skips the row; Monte Carlo keeps only what its metrics need). Rows go to
    `runlog` when given (and are returned). `stop_request()` is asked before every step; a
    reason it returns ends the run there, not completed (how the CLI turns Ctrl-C / SIGTERM into
    a clean stop at a step boundary).
    Exceptions propagate; the caller closes the log."""
    from companion.logs.runlog import _as_transition

    rows: list[dict[str, Any]] = runlog.rows if runlog is not None and runlog.keep_rows else []
    transitions: list[TransitionRecord] = []
    n_seen = 0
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
        step = machine.step(state)
        trs = machine.transitions
        while n_seen < len(trs):
            tr = _as_transition(trs[n_seen])
            n_seen += 1
            transitions.append(tr)
            if runlog is not None:
                runlog.transition(tr.t_s, tr.from_mode, tr.to_mode, tr.reason)
        mode = _mode_str(step.mode)
        if stop_on_abort and getattr(step, "aborted", False):
            why = next((tr.reason for tr in reversed(transitions) if "abort" in tr.reason), "")
            why = why or str(step.reason)
            return LoopOutcome(False, f"aborted: {why}", rows, transitions, t_s)
        if stop_after_mode is not None:
            if mode == stop_after_mode:
                seen_stop_mode = True
            elif seen_stop_mode:
                aborted = bool(getattr(step, "aborted", False))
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
        if getattr(step, "done", False):
            aborted = bool(getattr(step, "aborted", False))
            reason = str(getattr(step, "reason", "") or ("aborted" if aborted else "completed"))
            return LoopOutcome(not aborted, reason, rows, transitions, t_s)
        if step.command is None:
            raise SimulationError(f"mode machine gave no command at t={t_s:.3f} s in mode {step.mode}")
        actuator.apply(step.command, control_dt_s)
    return LoopOutcome(False, f"timeout: not done after {max_time_s:g} s", rows, transitions, t_s)


# ---------------------------------------------------------------------------------------------
# simulate: build the real pieces from a mission and run the loop


@dataclass
class ClosedLoop:
    """The real pieces of one offline run, built from a mission."""

    machine: ModeMachineLike
    plant: Any
    actuator: Actuator
    control_dt_s: float
    physics_dt_s: float
    max_time_s: float
    controller_name: str
    mission_name: str
    g_m_s2: float
    plant_params_dict: dict[str, Any]


def mission_vehicle(mission: Any) -> Any:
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
    mission: Any,
    *,
    controller: str | None,
    plant_params: Any | None,
    disturbance: Any,
    rng: np.random.Generator,
    attitude_path: str,
    physics_dt_s: float | None = None,
) -> ClosedLoop:
    """Plant, inner loop, controllers and mode machine for `mission` (see `simulate`).

    The controllers and the mode machine get the mission's nominal `CargoParams`; the plant gets
    `plant_params` (default: the mission's vehicle)."""
    from companion.control.factory import GainsError, make_controller_set
    from companion.flight.modes import ModeMachine
    from sitl_sim.plant.physics import Plant

    kind = controller or mission.controller.type
    if kind not in ("dq", "geometric"):
        raise SimulationError(f"controller: expected dq or geometric, got {kind!r}")
    nominal = mission.params
    gains = mission.controller.gains_for(kind) or None
    try:
        ctrls = make_controller_set(kind, nominal, gains)
    except GainsError as exc:
        raise SimulationError(f"{mission.source}: controller gains: {exc}") from None
    machine = ModeMachine(mission, ctrls, nominal)
    vp = plant_params if plant_params is not None else mission_vehicle(mission)
    dt = float(physics_dt_s if physics_dt_s is not None else mission.sim.dt_s)
    control_dt = 1.0 / float(mission.sim.control_rate_hz)
    n_sub = round(control_dt / dt)
    if n_sub < 1 or abs(n_sub * dt - control_dt) > 1e-9:
        raise SimulationError(f"physics step {dt:g} s does not divide the control period {control_dt:g} s")
    plant = Plant(vp, dt, rng, disturbance)
    sc = mission.scenario
    h = 0.5 * math.radians(sc.uav_yaw_deg)
    plant.set_state(uav_pos_enu_m=sc.uav_pos_enu_m, load_pos_enu_m=sc.load_pos_enu_m,
                    uav_quat_wxyz=(math.cos(h), 0.0, 0.0, math.sin(h)))
    actuator: Actuator
    if attitude_path == "torque":
        actuator = TorqueActuator(plant, dt)
    else:
        from sitl_sim.plant.inner_loop import InnerLoopSim, ThrustCurve

        inner = InnerLoopSim(plant)
        # the companion's newton→normalised map comes from the NOMINAL vehicle, as in flight
        curve = ThrustCurve(mission_vehicle(mission))
        actuator = InnerLoopActuator(inner, curve.newton_to_norm)
    return ClosedLoop(
        machine=machine,
        plant=plant,
        actuator=actuator,
        control_dt_s=control_dt,
        physics_dt_s=dt,
        max_time_s=float(mission.sim.duration_max_s),
        controller_name=kind,
        mission_name=mission.name,
        g_m_s2=float(nominal.g_m_s2),
        plant_params_dict=_vehicle_dict(vp),
    )


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    names = ("plant", "noise", "disturbance", "spare")
    seqs = np.random.SeedSequence(seed).spawn(len(names))
    return {n: np.random.Generator(np.random.PCG64(s)) for n, s in zip(names, seqs)}


def simulate(
    mission: Any,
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
    row_fn: Callable[[float, str, CargoState, Any], dict[str, Any] | None] | None = None,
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
    if attitude_path is None:
        attitude_path = getattr(getattr(mission, "sim", None), "attitude_path", "inner_loop")
    if seed is None:  # the mission's sim.seed (0 when it has none)
        seed = int(getattr(getattr(mission, "sim", None), "seed", 0))
    if attitude_path not in ATTITUDE_PATHS:
        raise SimulationError(
            f"attitude_path: expected one of {', '.join(ATTITUDE_PATHS)}, got {attitude_path!r}"
        )
    wall0 = time.perf_counter()
    rngs = _rngs(seed)
    built = build_closed_loop(mission, controller=controller, plant_params=plant_params,
                              disturbance=disturbance, rng=rngs["plant"], attitude_path=attitude_path,
                              physics_dt_s=physics_dt_s)
    noise = measurement_noise or MeasurementNoise()
    noise_rng = rngs["noise"]

    def measure() -> CargoState:
        return add_noise(cargo_state_from_plant(built.plant.state), noise, noise_rng)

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
        outcome = run_loop(built.machine, built.actuator, measure, control_dt_s=built.control_dt_s,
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
                                  t_start_s=0.0 if rows else None, t_end_s=t_end, extra=extra, **meta)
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
