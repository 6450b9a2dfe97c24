"""What the mode machine's guards are built from: a dwell timer with hysteresis, the measured
fluctuation of a signal, and the small geometry of attitudes they compare. Pure: no I/O.

A guard starts its timer when its condition holds at the tolerance, keeps it while the
condition holds at HYSTERESIS × the tolerance, and fires after the dwell (NOTES.md point 5).
"""

from __future__ import annotations

import math

from companion.model.state import Vec3

HYSTERESIS = 1.5  # a started guard survives tolerances × this


class DwellGuard:
    """Fires once `enter` has held and `stay` (the looser condition) has not failed since, for
    `dwell_s`. `stay` should be implied by `enter`."""

    def __init__(self, dwell_s: float) -> None:
        self.dwell_s = dwell_s
        self.since: float | None = None

    def reset(self) -> None:
        self.since = None

    def update(self, t_s: float, enter: bool, stay: bool) -> bool:
        if self.since is None:
            if enter:
                self.since = t_s
        elif not (stay or enter):
            self.since = None
        return self.since is not None and t_s - self.since >= self.dwell_s - 1e-9


class Fluctuation:
    """Exponentially weighted mean and σ of a vector signal (time constant `tau_s`): σ² is the
    weighted mean of |x − mean|², the spread about the running mean, so a steady offset adds
    nothing and a wandering (disturbed, noisy) signal adds its spread. Irregular steps are fine
    (the weight of a step is 1 − e^(−dt/τ)); σ is 0 until the first update after `reset`."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self.mean: Vec3 = (0.0, 0.0, 0.0)
        self._var = 0.0

    @property
    def sigma(self) -> float:
        return math.sqrt(self._var)

    def update(self, t_s: float, x: Vec3) -> float:
        if self._t is None:
            self._t, self.mean, self._var = t_s, x, 0.0
            return 0.0
        dt = max(0.0, t_s - self._t)
        self._t = t_s
        a = 1.0 - math.exp(-dt / self.tau_s) if self.tau_s > 0.0 else 1.0
        m = self.mean
        dx = (x[0] - m[0], x[1] - m[1], x[2] - m[2])
        self.mean = (m[0] + a * dx[0], m[1] + a * dx[1], m[2] + a * dx[2])
        # West's weighted incremental variance: var ← (1 − a)(var + a |dx|²)
        self._var = (1.0 - a) * (self._var + a * (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]))
        return self.sigma


def up_by(p: Vec3, h: float) -> Vec3:
    return (p[0], p[1], p[2] + h)


def yaw_of(q: tuple[float, float, float, float]) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def angle_deg(q: tuple[float, float, float, float], r: tuple[float, float, float, float]) -> float:
    """Rotation angle between two unit quaternions (either sign)."""
    c = abs(q[0] * r[0] + q[1] * r[1] + q[2] * r[2] + q[3] * r[3])
    return math.degrees(2.0 * math.acos(min(1.0, c)))


def level_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


