"""Typed, frozen state and command objects shared by the pure core and the shell.

Everything here is in the internal convention (docs/conventions.md): inertial ENU (z up),
body FLU (z along thrust), quaternions Hamilton w-first (w, x, y, z) rotating body vectors
into the inertial frame, SI units. Conversion to NED/FRD happens only in companion.link.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
QuatWXYZ = tuple[float, float, float, float]

# CargoState, Reference and Command are built several times per control step. A frozen
# dataclass's generated __init__ sets each field through object.__setattr__; these three set
# their slots through the slots' own descriptors instead (`_slot_setters`, bound once the class
# exists), which costs about two thirds as much and is just as final: assignment after __init__
# still raises FrozenInstanceError, and replace/fields/eq/hash/repr/pickle are the dataclass's.
_Setter = Callable[[object, object], None]


def _slot_setters(cls: type, names: tuple[str, ...]) -> tuple[_Setter, ...]:
    return tuple(cls.__dict__[n].__set__ for n in names)

ZERO3: Vec3 = (0.0, 0.0, 0.0)
IDENTITY_Q: QuatWXYZ = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True, init=False)
class CargoState:
    """What a controller measures: the UAV's pose and twist and the load's position and velocity."""

    t_s: float
    uav_pos_enu_m: Vec3
    uav_vel_enu_m_s: Vec3
    uav_quat_wxyz: QuatWXYZ
    uav_omega_flu_rad_s: Vec3
    load_pos_enu_m: Vec3
    load_vel_enu_m_s: Vec3

    def __init__(
        self,
        t_s: float,
        uav_pos_enu_m: Vec3,
        uav_vel_enu_m_s: Vec3,
        uav_quat_wxyz: QuatWXYZ,
        uav_omega_flu_rad_s: Vec3,
        load_pos_enu_m: Vec3,
        load_vel_enu_m_s: Vec3,
    ) -> None:
        t, up, uv, uq, uw, lp, lv = _CARGO_STATE_SET
        t(self, t_s)
        up(self, uav_pos_enu_m)
        uv(self, uav_vel_enu_m_s)
        uq(self, uav_quat_wxyz)
        uw(self, uav_omega_flu_rad_s)
        lp(self, load_pos_enu_m)
        lv(self, load_vel_enu_m_s)


_CARGO_STATE_SET = _slot_setters(CargoState, CargoState.__slots__)


@dataclass(frozen=True, slots=True, init=False)
class Reference:
    """A flat-output reference sample: position and its derivatives up to snap, plus yaw.

    `target` says what the position refers to: "load" (taut-cable phases) or "uav"
    (slack-cable phases: Setup, Land).
    """

    t_s: float
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3 = ZERO3
    acc_enu_m_s2: Vec3 = ZERO3
    jerk_enu_m_s3: Vec3 = ZERO3
    snap_enu_m_s4: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    target: str = "load"

    def __init__(
        self,
        t_s: float,
        pos_enu_m: Vec3,
        vel_enu_m_s: Vec3 = ZERO3,
        acc_enu_m_s2: Vec3 = ZERO3,
        jerk_enu_m_s3: Vec3 = ZERO3,
        snap_enu_m_s4: Vec3 = ZERO3,
        yaw_rad: float = 0.0,
        yaw_rate_rad_s: float = 0.0,
        target: str = "load",
    ) -> None:
        t, p, v, a, j, sn, y, yr, tg = _REFERENCE_SET
        t(self, t_s)
        p(self, pos_enu_m)
        v(self, vel_enu_m_s)
        a(self, acc_enu_m_s2)
        j(self, jerk_enu_m_s3)
        sn(self, snap_enu_m_s4)
        y(self, yaw_rad)
        yr(self, yaw_rate_rad_s)
        tg(self, target)


_REFERENCE_SET = _slot_setters(Reference, Reference.__slots__)


@dataclass(frozen=True, slots=True, init=False)
class Command:
    """A controller's output.

    The autopilot path uses `quat_wxyz` (desired attitude, FLU→ENU) + `thrust_n` (collective,
    along body z) + optional `body_rate_ff_flu_rad_s`. The paper's own torque-level path uses
    `thrust_n` + `torque_flu_nm`.
    """

    quat_wxyz: QuatWXYZ
    thrust_n: float
    body_rate_ff_flu_rad_s: Vec3 = ZERO3
    torque_flu_nm: Vec3 = ZERO3
    # controller internals worth logging (errors, desired cable direction, ...)
    debug: dict[str, float] = field(default_factory=dict, compare=False, hash=False)

    def __init__(
        self,
        quat_wxyz: QuatWXYZ,
        thrust_n: float,
        body_rate_ff_flu_rad_s: Vec3 = ZERO3,
        torque_flu_nm: Vec3 = ZERO3,
        debug: dict[str, float] | None = None,
    ) -> None:
        q, f, w, tau, dbg = _COMMAND_SET
        q(self, quat_wxyz)
        f(self, thrust_n)
        w(self, body_rate_ff_flu_rad_s)
        tau(self, torque_flu_nm)
        dbg(self, {} if debug is None else debug)


_COMMAND_SET = _slot_setters(Command, Command.__slots__)


@dataclass(frozen=True, slots=True)
class CargoParams:
    """Nominal parameters a controller uses (the plant may differ: Monte Carlo perturbs the plant)."""

    m_v_kg: float = 0.7
    m_l_kg: float = 0.05
    cable_length_m: float = 0.3
    inertia_diag_kg_m2: Vec3 = (0.005, 0.007, 0.006)
    g_m_s2: float = 9.81

    @property
    def m_total_kg(self) -> float:
        return self.m_v_kg + self.m_l_kg
