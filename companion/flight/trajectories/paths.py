"""Closed curves (circle, Gerono lemniscate) with a C³ timing law (`PathTrajectory`). Pure."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from companion.flight.trajectories.base import (
    Derivs,
    TrajectoryError,
    Window,
    add3,
    fill_pva_by_sampling,
    make_reference,
    scale3,
)
from companion.model.state import Reference, Vec3

# ---------------------------------------------------------------------------------------------
# Closed curves with a smooth timing law

PathFn = Callable[[float], Derivs]  # θ ↦ (f, f', f'', f''', f'''') with ' = d/dθ


def circle_path(radius_m: float) -> PathFn:
    """Circle in the horizontal plane, f(θ) = r (cos θ − 1, sin θ, 0): f(0) = 0, starts heading +y."""

    def f(th: float) -> Derivs:
        c, s = math.cos(th), math.sin(th)
        r = radius_m
        return (
            (r * (c - 1.0), r * s, 0.0),
            (-r * s, r * c, 0.0),
            (-r * c, -r * s, 0.0),
            (r * s, -r * c, 0.0),
            (r * c, r * s, 0.0),
        )

    return f


def lemniscate_path(half_width_m: float) -> PathFn:
    """Lemniscate of Gerono, f(θ) = a (sin θ, ½ sin 2θ, 0): f(0) = 0, crosses itself there."""

    def f(th: float) -> Derivs:
        a = half_width_m
        s1, c1 = math.sin(th), math.cos(th)
        s2, c2 = math.sin(2 * th), math.cos(2 * th)
        return (
            (a * s1, 0.5 * a * s2, 0.0),
            (a * c1, a * c2, 0.0),
            (-a * s1, -2 * a * s2, 0.0),
            (-a * c1, -4 * a * c2, 0.0),
            (a * s1, 8 * a * s2, 0.0),
        )

    return f


def smoothstep7(x: float) -> tuple[float, float, float, float, float]:
    """∫h, h, h', h'', h''' for h(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷ (h: 0 → 1, h', h'', h''' = 0 at ends)."""
    x2, x3, x4 = x * x, x**3, x**4
    return (
        7 * x4 * x - 14 * x4 * x2 + 10 * x4 * x3 - 2.5 * x4 * x4,
        35 * x4 - 84 * x4 * x + 70 * x4 * x2 - 20 * x4 * x3,
        140 * x3 - 420 * x4 + 420 * x4 * x - 140 * x4 * x2,
        420 * x2 - 1680 * x3 + 2100 * x4 - 840 * x4 * x,
        840 * x - 5040 * x2 + 8400 * x3 - 4200 * x4,
    )


@dataclass(frozen=True, slots=True)
class PathTrajectory:
    """A curve `path` (f(0) = 0) traversed from `start_pos_enu_m` for `turns` full turns of θ.

    θ̇ ramps 0 → ω over `ramp_s` (septic smoothstep), holds ω, and ramps back to 0 over the last
    `ramp_s`, so position starts and ends at rest with continuous snap. ω is chosen so the total
    θ is 2π·turns within `duration_s`: duration = 2π turns/ω + ramp_s.
    """

    start_pos_enu_m: Vec3
    path: PathFn
    period_s: float
    turns: float = 1.0
    ramp_s: float = 2.0
    yaw_rad: float = 0.0
    yaw_mode: str = "fixed"
    target: str = "load"

    def __post_init__(self) -> None:
        if not self.period_s > 0 or not self.turns > 0:
            raise TrajectoryError("period_s", "period_s and turns must be > 0")
        if not 0.0 <= self.ramp_s <= self.turns * self.period_s:
            raise TrajectoryError(
                "ramp_s",
                f"must be between 0 and turns * period_s = "
                f"{self.turns * self.period_s:g} s, got {self.ramp_s:g}",
            )
        if self.yaw_mode not in ("fixed", "tangent"):
            raise TrajectoryError("yaw_mode", f"must be fixed or tangent, got {self.yaw_mode!r}")

    @property
    def omega_rad_s(self) -> float:
        return 2.0 * math.pi / self.period_s

    @property
    def duration_s(self) -> float:
        return self.turns * self.period_s + self.ramp_s

    def _theta(self, t: float) -> tuple[float, float, float, float, float]:
        """θ and its time derivatives up to 4th order."""
        w, tr, T = self.omega_rad_s, self.ramp_s, self.duration_s
        if t <= 0.0:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        if t >= T:
            return (w * (T - tr), 0.0, 0.0, 0.0, 0.0)
        if tr > 0.0 and t < tr:
            H, h, h1, h2, h3 = smoothstep7(t / tr)
            return (w * tr * H, w * h, w * h1 / tr, w * h2 / tr**2, w * h3 / tr**3)
        if tr > 0.0 and t > T - tr:
            # mirror image of the ramp-up: θ(t) = θ_end − θ_up(T − t)
            H, h, h1, h2, h3 = smoothstep7((T - t) / tr)
            return (w * (T - tr) - w * tr * H, w * h, -w * h1 / tr, w * h2 / tr**2, -w * h3 / tr**3)
        return (w * (t - 0.5 * tr), w, 0.0, 0.0, 0.0)

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        th, s1, s2, s3, s4 = self._theta(t_s)
        f0, f1, f2, f3, f4 = self.path(th)
        p0 = self.start_pos_enu_m
        pos = add3(p0, f0)
        vel = scale3(s1, f1)
        acc = add3(scale3(s1 * s1, f2), scale3(s2, f1))
        jerk = add3(add3(scale3(s1**3, f3), scale3(3 * s1 * s2, f2)), scale3(s3, f1))
        snap = add3(
            add3(scale3(s1**4, f4), scale3(6 * s1 * s1 * s2, f3)),
            add3(scale3(3 * s2 * s2 + 4 * s1 * s3, f2), scale3(s4, f1)),
        )
        yaw, yaw_rate = self.yaw_rad, 0.0
        if self.yaw_mode == "tangent":
            # direction of f'(θ) (θ̇ ≥ 0, so it is the velocity direction whenever moving)
            n2 = f1[0] ** 2 + f1[1] ** 2
            if n2 > 1e-18:
                yaw = math.atan2(f1[1], f1[0])
                yaw_rate = (f1[0] * f2[1] - f1[1] * f2[0]) / n2 * s1
        return make_reference(t_s if stamp_s is None else stamp_s, (pos, vel, acc, jerk, snap), yaw, yaw_rate,
                              self.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        fill_pva_by_sampling(self, t_s, offsets_s, i, j, t0_s, out)
