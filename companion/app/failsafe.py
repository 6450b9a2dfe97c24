"""Failsafe checks for the offboard app: pure functions of the measured state, no I/O.

`FailsafeMonitor.check(...)` returns the first `Trip` (kind, reason, action) that applies, or
None. The app (companion.app.offboard) acts on it: stop the controller, stop streaming setpoints,
command Hold (or Land) by DO_SET_MODE, log why. Kinds:

- `telemetry_timeout`: no vehicle attitude or position for `telemetry_timeout_s` (default 0.3 s,
  receiver clock);
- `load_timeout`: no load ODOMETRY for `load_timeout_s` (default 0.3 s);
- `tilt`: angle between the body z axis and the inertial up axis above `tilt_max_deg`;
- `swing`: angle between the cable (load → UAV) and up above `swing_max_deg` — only checked in
  the taut phases (Raise, Track, Hold, Lower), since the cable starts slack and sideways;
- `speed`: UAV or load speed above `speed_max_m_s`;
- `geofence`: UAV or load position outside the box [geofence_min_enu_m, geofence_max_enu_m].
The app adds `mode_lost` (another client or the pilot left OFFBOARD), `interrupt` (SIGINT /
SIGTERM) and `link` (transport error) itself, with the same Trip type.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from companion.model.state import CargoState, Vec3
from companion.model.vec3 import norm3

TAUT_MODES = frozenset({"raise", "track", "hold", "lower"})
ACTIONS = ("hold", "land")


@dataclass(frozen=True, slots=True)
class Limits:
    tilt_max_deg: float = 45.0
    swing_max_deg: float = 45.0
    speed_max_m_s: float = 5.0
    geofence_min_enu_m: Vec3 = (-50.0, -50.0, -0.5)
    geofence_max_enu_m: Vec3 = (50.0, 50.0, 30.0)

    def contains(self, p: Vec3, margin_m: float = 0.0) -> bool:
        lo, hi = self.geofence_min_enu_m, self.geofence_max_enu_m
        return all(lo[i] + margin_m <= p[i] <= hi[i] - margin_m for i in range(3))


@dataclass(frozen=True, slots=True)
class FailsafeConfig:
    telemetry_timeout_s: float = 0.3
    load_timeout_s: float = 0.3
    action: str = "hold"  # hold | land
    on_interrupt: str = "hold"  # hold | land (after Hold)


@dataclass(frozen=True, slots=True)
class Trip:
    kind: str
    reason: str
    action: str  # "hold" or "land"


def tilt_deg(quat_wxyz: tuple[float, float, float, float]) -> float:
    """Angle between body z (FLU) and inertial up (ENU) for a unit quaternion body → inertial."""
    _, x, y, _ = quat_wxyz
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))


class FailsafeMonitor:
    def __init__(self, limits: Limits | None = None, config: FailsafeConfig | None = None) -> None:
        self.limits = limits or Limits()
        self.config = config or FailsafeConfig()
        if self.config.action not in ACTIONS:
            raise ValueError(f"failsafe action must be one of {ACTIONS}, got {self.config.action!r}")

    def check_staleness(self, staleness_s: Mapping[str, float]) -> Trip | None:
        cfg = self.config
        worst_vehicle = max(staleness_s.get("attitude", math.inf), staleness_s.get("position", math.inf))
        if worst_vehicle > cfg.telemetry_timeout_s:
            return Trip(
                "telemetry_timeout",
                f"no vehicle telemetry for {worst_vehicle:.3f} s (limit {cfg.telemetry_timeout_s} s)",
                cfg.action,
            )
        load = staleness_s.get("load", math.inf)
        if load > cfg.load_timeout_s:
            return Trip(
                "load_timeout", f"no load state for {load:.3f} s (limit {cfg.load_timeout_s} s)", cfg.action
            )
        return None

    def check_state(self, state: CargoState, mode: str, swing_deg: float | None = None) -> Trip | None:
        lim, act = self.limits, self.config.action
        tilt = tilt_deg(state.uav_quat_wxyz)
        if tilt > lim.tilt_max_deg:
            return Trip("tilt", f"tilt {tilt:.1f} deg > {lim.tilt_max_deg} deg", act)
        if swing_deg is not None and mode.lower() in TAUT_MODES and swing_deg > lim.swing_max_deg:
            return Trip("swing", f"swing {swing_deg:.1f} deg > {lim.swing_max_deg} deg in {mode}", act)
        for who, v in (("UAV", state.uav_vel_enu_m_s), ("load", state.load_vel_enu_m_s)):
            s = norm3(v)
            if s > lim.speed_max_m_s:
                return Trip("speed", f"{who} speed {s:.2f} m/s > {lim.speed_max_m_s} m/s", act)
        for who, p in (("UAV", state.uav_pos_enu_m), ("load", state.load_pos_enu_m)):
            if not lim.contains(p):
                return Trip(
                    "geofence",
                    f"{who} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m ENU outside the geofence "
                    f"{lim.geofence_min_enu_m}..{lim.geofence_max_enu_m}",
                    act,
                )
        return None

    def check(
        self,
        state: CargoState | None,
        staleness_s: Mapping[str, float],
        mode: str,
        swing_deg: float | None = None,
    ) -> Trip | None:
        trip = self.check_staleness(staleness_s)
        if trip is not None or state is None:
            return trip
        return self.check_state(state, mode, swing_deg)
