"""What the offline loop measures: the `CargoState` of the plant, exact or with white noise, and
whether it has diverged.

- `cargo_state_from_plant(ps)`: the exact state of a `PlantState` (at its time or a given one);
- `cargo_state_from_kinematics(k)`: the same numbers from `Plant.kinematics` (no derivative
  evaluation: the per-step measurement);
- `add_noise(s, noise, rng)`: `s` with the white noise of `MeasurementNoise`, drawn from `rng`;
- `diverged_reason(s)`: why a state is non-finite or absurd, else None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.algebra.quaternion import Quaternion
from companion.model.state import CargoState

if TYPE_CHECKING:  # the plant (numba) is imported only when a simulation runs
    from sitl_sim.plant.physics import PlantState

# a run is declared diverged (and stopped) beyond these
DIVERGED_DIST_M = 1000.0
DIVERGED_SPEED_M_S = 200.0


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
    # positional, tuple slices: one C call per vector (this runs every control step)
    return CargoState(k[0], k[1:4], k[4:7], k[7:11], k[11:14], k[14:17], k[17:20])  # type: ignore[arg-type]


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


def diverged_reason(s: CargoState) -> str | None:
    """A reason when the state is non-finite or absurd (NaN spreads through the coupled dynamics
    within a step, so the UAV position/velocity, its attitude and the load position suffice)."""
    up, uv, q, lp = s.uav_pos_enu_m, s.uav_vel_enu_m_s, s.uav_quat_wxyz, s.load_pos_enu_m
    if not math.isfinite(up[0] + up[1] + up[2] + uv[0] + uv[1] + uv[2] + q[0] + q[1] + q[2] + q[3]
                         + lp[0] + lp[1] + lp[2]):
        return "diverged: non-finite state"
    d, v = DIVERGED_DIST_M, DIVERGED_SPEED_M_S
    # every step: finite values inside both boxes (the same decision as the max(abs(...)) below)
    if (-d <= up[0] <= d and -d <= up[1] <= d and -d <= up[2] <= d
            and -v <= uv[0] <= v and -v <= uv[1] <= v and -v <= uv[2] <= v):
        return None
    if max(abs(up[0]), abs(up[1]), abs(up[2])) > DIVERGED_DIST_M:
        return f"diverged: UAV more than {DIVERGED_DIST_M:g} m away"
    if max(abs(uv[0]), abs(uv[1]), abs(uv[2])) > DIVERGED_SPEED_M_S:
        return f"diverged: UAV faster than {DIVERGED_SPEED_M_S:g} m/s"
    return None
