"""Typed, frozen state and command objects shared by the pure core and the shell.

Everything here is in the internal convention (docs/conventions.md): inertial ENU (z up),
body FLU (z along thrust), quaternions Hamilton w-first (w, x, y, z) rotating body vectors
into the inertial frame, SI units. Conversion to NED/FRD happens only in companion.link.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
QuatWXYZ = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
IDENTITY_Q: QuatWXYZ = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class CargoState:
    """What a controller measures: the UAV's pose and twist and the load's position and velocity."""

    t_s: float
    uav_pos_enu_m: Vec3
    uav_vel_enu_m_s: Vec3
    uav_quat_wxyz: QuatWXYZ
    uav_omega_flu_rad_s: Vec3
    load_pos_enu_m: Vec3
    load_vel_enu_m_s: Vec3


@dataclass(frozen=True, slots=True)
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


@dataclass(frozen=True, slots=True)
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
