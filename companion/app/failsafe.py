"""The app's own failsafes: what the mode machine cannot see. Pure functions, no I/O.

`FailsafeMonitor.check_staleness(staleness_s)` returns a `Trip` (kind, reason, action) or None:

- `telemetry_timeout`: no vehicle attitude or position for `failsafes.telemetry_timeout_s`
  (receiver clock);
- `load_timeout`: no load ODOMETRY for `failsafes.load_timeout_s`.

The app (companion.app.offboard) acts on a trip: stop the controller and the setpoint stream,
command PX4 Hold (or Land, `failsafes.action`) by DO_SET_MODE, log why. It adds `mode_lost`
(another client or the pilot left OFFBOARD), `interrupt`, `controller` (an exception in the
step) and `timeout` itself, with the same Trip type. The flight envelope (tilt, swing, speed,
geofence) is not here: the mission step checks it once for fly and simulate alike
(companion.flight.limits) and the mode machine flies its recovery.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from companion.mission.schema import ACTIONS, Failsafes


@dataclass(frozen=True, slots=True)
class Trip:
    kind: str
    reason: str
    action: str  # "hold" or "land"


class FailsafeMonitor:
    def __init__(self, failsafes: Failsafes | None = None) -> None:
        self.config = failsafes or Failsafes()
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
