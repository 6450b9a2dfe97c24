"""The typed mission: frozen dataclasses that `companion.mission.load` fills from YAML.

Every field has its unit in its name and a default; docs/missions.md documents each one.
`MissionError` is the one error a bad mission raises (`file:line: field: message`).
Pure data: imports nothing of the project beyond the model's types; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from companion.control.factory import KINDS
from companion.errors import CargoDqError
from companion.link.backend_registry import BACKENDS as _BACKEND_FACTORIES
from companion.model.state import CargoParams, Vec3
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.scenario import Scenario  # the one start scenario (radians); YAML gives degrees

CONTROLLER_TYPES = KINDS  # the one list: companion.control.factory
BACKENDS = tuple(_BACKEND_FACTORIES)  # the one list: companion.link.backend_registry
ACTIONS = ("hold", "land")
ATTITUDE_PATHS = ("inner_loop", "torque")
RAISE_PROFILES = ("cosine", "literal")
SETUP_PROFILES = ("min_snap", "step")
DISTURBANCE_MODELS = ("none", "constant", "white", "ou")
PERTURBED = ("m_v", "m_l", "cable_length", "inertia")



class MissionError(CargoDqError):
    """A bad mission: `file:line: field: message` in one line (`line` None when unknown)."""

    def __init__(self, file: str, line: int | None, field: str, message: str) -> None:
        super().__init__(message, file=file, line=line, field=field)

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across worker processes
        return (MissionError, (self.file, self.line, self.field, self.message))


# ---------------------------------------------------------------------------------------------
# The typed mission


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """`type` is the family used unless the command line says otherwise. `dq_gains` and
    `geometric_gains` are full gains mappings in companion.control.gains form, resolved as
    defaults → file; geometric gains not given in the file are matched to the DQ gains by
    companion.control.gains.match_geometric_gains (the fair-comparison rule)."""

    type: str = "dq"
    dq_gains: dict[str, Any] = field(default_factory=dict)
    geometric_gains: dict[str, Any] = field(default_factory=dict)

    def gains_for(self, kind: str) -> dict[str, Any]:
        if kind == "dq":
            return self.dq_gains
        if kind == "geometric":
            return self.geometric_gains
        raise ValueError(f"unknown controller kind {kind!r}")


@dataclass(frozen=True, slots=True)
class SetupPhase:
    """Fly the UAV alone (slack cable) to `target_enu_m` (None: right above the load's start,
    one cable length up). Guard → Pull (companion.flight.modes): the move finished; the cable straight,
    |T_v − T_l| ≥ l − max(cable_tol_m, cable_tol_rel·l), and within swing_tol_deg of vertical;
    UAV position error ≤ pos_tol_m + noise_k·σ_p (capped at pos_tol_max_m), speed ≤ vel_tol_m_s
    + noise_k·σ_v (capped at vel_tol_max_m_s), where σ_p, σ_v are the measured fluctuations of
    the error and the speed (exponential window window_s after the move: what disturbance and
    noise leave); attitude within att_tol_deg of level at the Setup yaw and body rates ≤
    rate_tol_rad_s; all held for dwell_s (with hysteresis: once counting, the timer survives
    tolerances × hysteresis). Without disturbance σ ≈ 0 and the tolerances are the given ones;
    a UAV that cannot get within pos_tol_max_m times out (→ Land)."""

    target_enu_m: Vec3 | None = None
    yaw_deg: float | None = None  # None: the scenario's start yaw
    profile: str = "min_snap"  # min_snap: smooth rest-to-rest move; step: the target at once
    duration_s: float = 2.5
    pos_tol_m: float = 0.03
    vel_tol_m_s: float = 0.05
    att_tol_deg: float = 5.0  # UAV attitude within this of level at the Setup yaw ...
    rate_tol_rad_s: float = 0.2  # ... and body rates below this (the paper's (q_ve, ξ_ve) → (1, 0))
    cable_tol_m: float = 0.02
    dwell_s: float = 0.2
    timeout_s: float = 15.0
    # robustness to disturbance and model error (docs/missions.md, "Setup guard"):
    cable_tol_rel: float = 0.1  # cable straight: |T_v − T_l| ≥ l − max(cable_tol_m, cable_tol_rel·l)
    swing_tol_deg: float = 10.0  # ... and within this of vertical (the UAV over the load)
    noise_k: float = 2.0  # tolerances widen by noise_k × the measured fluctuation (σ) ...
    window_s: float = 1.0  # ... estimated with this exponential time constant after the move ...
    pos_tol_max_m: float | None = None  # ... up to this (None: l/2): beyond it Setup times out
    vel_tol_max_m_s: float | None = None  # (None: 4 × vel_tol_m_s)
    # the load dragged more than max(pos_tol_m, l·tan(swing_tol_deg)/2) since the target was set
    # (a taut, tilted cable pulls it over the ground): move the target over it, at most this often
    retargets: int = 3


@dataclass(frozen=True, slots=True)
class PullPhase:
    """Cable straight, load on the ground, tension rising (load controller, load held where it
    is). Guard → Raise: |T_v − T_l| ≥ l − max(cable_tol_m, setup.cable_tol_rel·l), the UAV not
    sinking and commanded thrust ≥ thrust_ratio·m_v g (tension rising) for dwell_s — or the load
    already above its start by liftoff_m (the physics disagreed). The cable slack again for
    failsafes.cable_slack_dwell_s → back to Setup over the load (at most `retries` times, then
    the timeout's abort)."""

    thrust_ratio: float = 1.0
    cable_tol_m: float = 0.02
    liftoff_m: float = 0.02
    dwell_s: float = 0.05
    timeout_s: float = 3.0
    # the cable goes slack again in Pull (|T_v − T_l| < l − tol for failsafes.cable_slack_dwell_s,
    # the UAV sinking): back to Setup, re-targeted over the load, at most this many times
    retries: int = 2


@dataclass(frozen=True, slots=True)
class RaisePhase:
    """Lift the load by height_m (cosine profile) or by Table I's literal ż = v_peak sin(πt/T).
    Abort (set down, report) if the load is not liftoff_m above its start liftoff_timeout_s into
    the phase. Ends when the reference ends (and, if settle_tol_m is set, the load error is
    below it for dwell_s)."""

    height_m: float = 0.9
    profile: str = "cosine"
    duration_s: float = 3.0
    v_peak_m_s: float = 0.5
    liftoff_m: float = 0.02
    liftoff_timeout_s: float = 2.0
    settle_tol_m: float | None = None
    dwell_s: float = 0.1
    timeout_s: float = 10.0


@dataclass(frozen=True, slots=True)
class TrackPhase:
    """The load follows `trajectory` (companion.flight.trajectories.make_trajectory type and params),
    starting where Raise ended."""

    trajectory: str = "paper_table1"
    params: dict[str, Any] = field(default_factory=dict)
    settle_tol_m: float | None = None
    dwell_s: float = 0.1
    timeout_s: float = 120.0


@dataclass(frozen=True, slots=True)
class TimedPhase:
    """Hold / Release: stay put for duration_s. No guard, so no timeout: the phase ends with its
    duration (tension lost, limits and failsafes still abort it)."""

    duration_s: float = 2.0


@dataclass(frozen=True, slots=True)
class LowerPhase:
    """Lower the load (min-snap, peak speed_m_s) to height_m above its ground height."""

    height_m: float = 0.05
    speed_m_s: float = 0.3
    settle_tol_m: float | None = 0.03
    dwell_s: float = 0.2
    timeout_s: float = 20.0


@dataclass(frozen=True, slots=True)
class SetDownPhase:
    """UAV alone (pose controller) descends at speed_m_s to l − slack_m above the load's ground
    height. Guard → Release: |T_v − T_l| < l − cable_tol_m (cable slack), the load within
    ground_tol_m of its start height and its speed ≤ vel_tol_m_s, for dwell_s. From high up (an
    abort) the descent runs at the landing speed until the load is near the ground."""

    speed_m_s: float = 0.1
    slack_m: float = 0.1
    cable_tol_m: float = 0.03
    ground_tol_m: float = 0.05  # the load is on the ground: within this of its start height
    vel_tol_m_s: float = 0.1
    dwell_s: float = 0.2
    timeout_s: float = 15.0


@dataclass(frozen=True, slots=True)
class LandPhase:
    """UAV moves to offset_enu_m (horizontal) from the load, then descends at speed_m_s to
    touchdown_z_m (None: the scenario's UAV start height). Guard → Done: height ≤ touchdown_z_m +
    touchdown_tol_m and speed ≤ vel_tol_m_s for dwell_s."""

    offset_enu_m: Vec3 | None = None  # None: (l/2, 0, 0), inside the cable's reach
    speed_m_s: float = 0.3
    touchdown_z_m: float | None = None
    touchdown_tol_m: float = 0.03
    vel_tol_m_s: float = 0.1
    dwell_s: float = 0.3
    timeout_s: float = 30.0


@dataclass(frozen=True, slots=True)
class Phases:
    setup: SetupPhase = SetupPhase()
    pull: PullPhase = PullPhase()
    raise_: RaisePhase = RaisePhase()
    track: TrackPhase = TrackPhase()
    hold: TimedPhase = TimedPhase()
    # the delivery cycle runs only when `lower` is given in the file
    lower: LowerPhase | None = None
    set_down: SetDownPhase = SetDownPhase()
    release: TimedPhase = TimedPhase(duration_s=1.0)
    land: LandPhase = LandPhase()

    @property
    def delivery(self) -> bool:
        return self.lower is not None


@dataclass(frozen=True, slots=True)
class Geofence:
    min_enu_m: Vec3 = (-20.0, -20.0, -0.5)
    max_enu_m: Vec3 = (20.0, 20.0, 15.0)

    def contains(self, p: Vec3) -> bool:
        lo, hi = self.min_enu_m, self.max_enu_m
        return lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and lo[2] <= p[2] <= hi[2]


@dataclass(frozen=True, slots=True)
class Limits:
    tilt_max_deg: float = 45.0
    swing_max_deg: float = 45.0
    speed_max_m_s: float = 5.0
    geofence: Geofence = Geofence()
    # the load's error from its reference in Track and Hold above this for track_error_dwell_s:
    # the abort path, and the run is not `completed` (a sequence that ran is not a success)
    track_error_max_m: float = 0.25
    track_error_dwell_s: float = 0.2


@dataclass(frozen=True, slots=True)
class Failsafes:
    telemetry_timeout_s: float = 0.3
    load_timeout_s: float = 0.3
    action: str = "hold"  # on telemetry/load timeout or a limit: PX4 Hold or Land
    on_interrupt: str = "hold"  # Ctrl-C / SIGTERM
    cable_slack_tol_m: float = 0.03  # tension lost: |T_v − T_l| < l − tol ...
    cable_slack_dwell_s: float = 0.15  # ... for this long (taut modes) → hover and land
    hover_s: float = 2.0  # how long the mode machine hovers after an abort before landing


@dataclass(frozen=True, slots=True)
class LinkSigning:
    """MAVLink 2 signing (docs/security.md): the 32-byte key file (a path relative to the
    mission file is resolved against its folder) and whether unsigned vehicle/load messages
    are dropped."""

    key_file: str
    require: bool = True


@dataclass(frozen=True, slots=True)
class LinkConfig:
    connect: str | None = None  # None: start the bundled simulator
    backend: str = "pymavlink"
    load_compid: int = 197  # component id whose ODOMETRY carries the load state
    mpc_thr_hover: float | None = None  # None: read PARAM MPC_THR_HOVER from the autopilot
    real_hardware: bool = False
    signing: LinkSigning | None = None  # None: no signing


@dataclass(frozen=True, slots=True)
class SimConfig:
    dt_s: float = 0.001
    # the one control rate of simulate and fly (the YAML key link.rate_hz is an alias of it)
    control_rate_hz: float = 100.0
    attitude_path: str = "inner_loop"
    duration_max_s: float = 120.0
    seed: int = 0  # every random draw of simulate / the bundled simulator of fly (CLI --seed wins)


@dataclass(frozen=True, slots=True)
class Disturbance:
    """Disturbance force (N, inertial) on the UAV and torque (N m, body) on its inputs:
    `model` none | constant (one draw per run) | white (a draw per control step) | ou
    (Ornstein-Uhlenbeck with time constant tau_s), standard deviations per axis."""

    model: str = "ou"
    force_sigma_n: float = 0.1
    torque_sigma_nm: float = 0.002
    tau_s: float = 0.5


@dataclass(frozen=True, slots=True)
class MonteCarloConfig:
    snr_db: float = 35.0
    perturb: tuple[str, ...] = PERTURBED
    disturbance: Disturbance = Disturbance()


@dataclass(frozen=True, slots=True)
class Mission:
    name: str
    source: str  # the mission file ("<string>" for mission_from_text)
    vehicle: VehicleParams  # the plant's nominal parameters
    params: CargoParams  # the controllers' nominal parameters, from the vehicle
    controller: ControllerConfig
    phases: Phases
    limits: Limits
    failsafes: Failsafes
    link: LinkConfig
    scenario: Scenario
    sim: SimConfig
    montecarlo: MonteCarloConfig


# ---------------------------------------------------------------------------------------------
# Node walking with line numbers
