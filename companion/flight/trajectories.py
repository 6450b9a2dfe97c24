"""Reference trajectories: pure functions of time giving a `companion.model.state.Reference`.

Every trajectory here is a `Trajectory`: `sample(t_s)` takes the time since the trajectory
began (local time) and returns position, velocity, acceleration, jerk and snap — all
analytic, never differenced — plus a yaw and yaw rate. Before 0 it returns its start point,
after `duration_s` its end point, both at rest (all derivatives zero). The caller (the mode
machine) shifts `Reference.t_s` to its own clock.

Contents:
- `Hold`: a fixed point.
- `PaperRaise`: Table I's Raise phase, literal (ż = 0.5 sin(πt/3) for 3 s, climbs 3/π ≈ 0.955 m)
  or faithful (z = (H/2)(1 − cos(πt/T)), ends at H at rest). Both start and end with an
  acceleration step (the cosine's acceleration is (H/2)(π/T)² at t = 0 and −(H/2)(π/T)² at T).
- `PaperTrack`: Table I's Track phase read as velocities (NOTES.md point 4): ẋ = sin(πt/6),
  ẏ = 0.5 sin(πt/6), ż = max(0, 0.5 sin(πt/3)) for 6 s, integrated analytically from the start
  point. Honest kinks: acceleration steps at t = 0 (ẍ, ÿ jump to π/6, π/12; z̈ to π/6) and at
  t = 6 (ẍ, ÿ jump back from −π/6, −π/12), and ż has a corner at t = 3 (z̈ jumps from −π/6 to 0).
  With `blend_s` = τ > 0 it is a different, smoothed trajectory: the profile convolved with a
  jerk-limited kernel over τ (same end point, τ longer, no steps; see `PaperTrack`).
- `Waypoints`: rest-to-rest segments through a list of points, minimum-jerk (quintic; jerk
  steps at each join) or minimum-snap (septic; velocity, acceleration and jerk zero at each
  join, snap steps), durations given or computed from a peak speed.
- `PathTrajectory` with `circle_path` / `lemniscate_path` (Gerono: x = a sin θ,
  y = (a/2) sin 2θ): a closed curve traversed with a phase θ(t) that ramps from rest to a
  constant rate and back with a C³ (septic smoothstep) rate profile, so the trajectory starts
  and ends at rest and its snap is continuous. Derivatives by Faà di Bruno's formula from the
  curve's analytic θ-derivatives.
- `YawBlend` / `blend_yaw_from(traj, yaw)`: a trajectory whose yaw reference starts at `yaw` and
  blends into its own (min-snap, ≤ 1 rad/s extra), so the yaw never steps between phases.
- `make_trajectory(kind, params, start_pos_enu_m, start_yaw_rad)`: the factory the mission
  loader and the mode machine use; every trajectory starts exactly at `start_pos_enu_m`.

Yaw: "fixed" (the given yaw, default the start yaw) or "tangent" (along the path's tangent,
atan2(ẏ, ẋ) taken from the curve's θ-derivative so it is defined at rest too; yaw rate
analytic). No I/O, no numpy needed: plain floats are faster for single samples.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from companion.errors import CargoDqError
from companion.model.state import ZERO3, Reference, Vec3

__all__ = [
    "TRAJECTORY_TYPES",
    "Hold",
    "PaperRaise",
    "PaperTrack",
    "PathTrajectory",
    "Trajectory",
    "TrajectoryError",
    "Waypoints",
    "YawBlend",
    "blend_yaw_from",
    "circle_path",
    "lemniscate_path",
    "make_trajectory",
]

# rest-to-rest peak speed of s(τ) per unit distance and unit time
MIN_JERK_PEAK = 15.0 / 8.0  # 1.875: max of 30τ²(1−τ)² at τ = 1/2
MIN_SNAP_PEAK = 35.0 / 16.0  # 2.1875: max of 140τ³(1−τ)³ at τ = 1/2


class TrajectoryError(CargoDqError, ValueError):
    """Bad trajectory parameters; `field` names the parameter (str: `field: message`)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message, field=field)


@runtime_checkable
class Trajectory(Protocol):
    @property
    def duration_s(self) -> float: ...  # read-only: implementations may compute it

    def sample(self, t_s: float) -> Reference: ...


Derivs = tuple[Vec3, Vec3, Vec3, Vec3, Vec3]  # position, velocity, acceleration, jerk, snap


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(k: float, a: Vec3) -> Vec3:
    return (k * a[0], k * a[1], k * a[2])


def _rest(p: Vec3) -> Derivs:
    return (p, ZERO3, ZERO3, ZERO3, ZERO3)


def _ref(t_s: float, d: Derivs, yaw: float, yaw_rate: float, target: str) -> Reference:
    return Reference(
        t_s=t_s,
        pos_enu_m=d[0],
        vel_enu_m_s=d[1],
        acc_enu_m_s2=d[2],
        jerk_enu_m_s3=d[3],
        snap_enu_m_s4=d[4],
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
        target=target,
    )


def _vec3(v: Any, field: str) -> Vec3:
    if isinstance(v, str | bytes) or not isinstance(v, Sequence) or len(v) != 3:
        raise TrajectoryError(field, f"expected a list of 3 numbers, got {v!r}")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise TrajectoryError(field, f"expected a list of 3 finite numbers, got {v!r}")
        out.append(float(x))
    return (out[0], out[1], out[2])


def _positive(v: Any, field: str, *, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrajectoryError(field, f"expected a finite number, got {v!r}")
    if v < 0 or (v == 0 and not allow_zero):
        raise TrajectoryError(field, f"must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")
    return float(v)


def _number(v: Any, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrajectoryError(field, f"expected a finite number, got {v!r}")
    return float(v)


# ---------------------------------------------------------------------------------------------
# Hold


@dataclass(frozen=True, slots=True)
class Hold:
    """A fixed point held for `duration_s` (may be math.inf)."""

    pos_enu_m: Vec3
    duration_s: float = math.inf
    yaw_rad: float = 0.0
    target: str = "load"

    def sample(self, t_s: float) -> Reference:
        return _ref(t_s, _rest(self.pos_enu_m), self.yaw_rad, 0.0, self.target)


# ---------------------------------------------------------------------------------------------
# Table I


@dataclass(frozen=True, slots=True)
class PaperRaise:
    """Table I's Raise phase, vertical only, from `start_pos_enu_m`.

    profile "literal": ż = v_peak sin(πt/T) with v_peak = 0.5 m/s, T = 3 s (climbs 2 v_peak T/π);
    profile "cosine": z = (H/2)(1 − cos(πt/T)), climbs exactly `height_m`.
    Either way z(t) = z0 + (h/2)(1 − cos(πt/T)) with h the climb, so one formula serves both.
    """

    start_pos_enu_m: Vec3
    climb_m: float
    duration_s: float = 3.0
    yaw_rad: float = 0.0
    target: str = "load"

    @staticmethod
    def literal(
        start_pos_enu_m: Vec3, v_peak_m_s: float = 0.5, duration_s: float = 3.0, yaw_rad: float = 0.0
    ) -> PaperRaise:
        return PaperRaise(start_pos_enu_m, 2.0 * v_peak_m_s * duration_s / math.pi, duration_s, yaw_rad)

    @staticmethod
    def cosine(
        start_pos_enu_m: Vec3, height_m: float, duration_s: float = 3.0, yaw_rad: float = 0.0
    ) -> PaperRaise:
        return PaperRaise(start_pos_enu_m, height_m, duration_s, yaw_rad)

    def _derivs(self, t: float) -> Derivs:
        x0, y0, z0 = self.start_pos_enu_m
        if t <= 0.0:
            return _rest(self.start_pos_enu_m)
        if t >= self.duration_s:
            return _rest((x0, y0, z0 + self.climb_m))
        w = math.pi / self.duration_s
        a = 0.5 * self.climb_m
        c, s = math.cos(w * t), math.sin(w * t)
        return (
            (x0, y0, z0 + a * (1.0 - c)),
            (0.0, 0.0, a * w * s),
            (0.0, 0.0, a * w * w * c),
            (0.0, 0.0, -a * w**3 * s),
            (0.0, 0.0, -a * w**4 * c),
        )

    def sample(self, t_s: float) -> Reference:
        return _ref(t_s, self._derivs(t_s), self.yaw_rad, 0.0, self.target)


def _sin_vel_axis(t: float, v_peak: float, w: float, t_end: float) -> tuple[float, ...]:
    """Axis with velocity v_peak sin(w t) on [0, t_end] (then rest): (p − p0, v, a, j, s)."""
    if t <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    if t >= t_end:
        return (v_peak / w * (1.0 - math.cos(w * t_end)), 0.0, 0.0, 0.0, 0.0)
    c, s = math.cos(w * t), math.sin(w * t)
    return (v_peak / w * (1.0 - c), v_peak * s, v_peak * w * c, -v_peak * w * w * s, -v_peak * w**3 * c)


# Gauss–Legendre nodes/weights on [0, 1] (16 points): exact for polynomials to degree 31, so for the
# kernel (degree 6) times a sinusoid over a smooth piece it is exact to rounding for the blend lengths
# allowed (phase span ≤ π per piece)
_GL_X, _GL_WX = np.polynomial.legendre.leggauss(16)
_GL_U = tuple(float(x) for x in (_GL_X + 1.0) / 2.0)
_GL_W = tuple(float(x) for x in _GL_WX / 2.0)


def _blend_kernel(s: float, tau: float) -> tuple[float, float]:
    """k(s) = (140/τ) u³(1 − u)³, u = s/τ, on [0, τ] (∫k = 1; k, k′, k″ vanish at both ends) and k′(s)."""
    if s <= 0.0 or s >= tau:
        return 0.0, 0.0
    u = s / tau
    v = 1.0 - u
    return 140.0 / tau * u**3 * v**3, 140.0 / tau**2 * (3.0 * u * u * v**3 - 3.0 * u**3 * v * v)


def _blend_cdf(s: float, tau: float) -> float:
    """∫₀^s k: the septic smoothstep 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷ of u = s/τ (0 before, 1 after)."""
    u = min(1.0, max(0.0, s / tau))
    return u**4 * (35.0 + u * (-84.0 + u * (70.0 - 20.0 * u)))


def _blended_sin_axes(t: float, w: float, t_end: float, tau: float) -> tuple[float, float, float, float]:
    """Kernel sums for an axis with velocity V sin(w t') on [0, t_end] (rest before and after):
    K_on = ∫k, C = ∫k cos(w(t − σ)), S = ∫k sin(w(t − σ)) over the σ ∈ [0, τ] where 0 < t − σ < t_end
    (one smooth piece: 16-point Gauss–Legendre, exact to rounding), and K_after = ∫k over the σ
    where t − σ ≥ t_end (analytic)."""
    lo, hi = max(0.0, t - t_end), min(tau, t)
    k_on = c_sum = s_sum = 0.0
    if hi > lo:
        span = hi - lo
        for u, wq in zip(_GL_U, _GL_W, strict=True):
            sig = lo + u * span
            x = sig / tau
            kw = 140.0 * x**3 * (1.0 - x) ** 3 * wq * span / tau
            ph = w * (t - sig)
            k_on += kw
            c_sum += kw * math.cos(ph)
            s_sum += kw * math.sin(ph)
    return k_on, c_sum, s_sum, _blend_cdf(t - t_end, tau)


def _blended_axis(t: float, v_peak: float, w: float, t_end: float, tau: float,
                  sums: tuple[float, float, float, float] | None = None) -> tuple[float, ...]:
    """`_sin_vel_axis` convolved with the blend kernel: (p − p0, v, a, j, s)(t) = ∫₀^τ k(σ) f(t − σ) dσ.

    Position, velocity and acceleration are continuous in the Table I profile, so their blends are
    the kernel integral of the profile's own analytic p, v, a: on the moving piece p − p0 =
    (V/w)(1 − cos), v = V sin, a = V w cos, after it p − p0 = (V/w)(1 − cos(w t_end)). Jerk and snap:
    the derivatives fall on the profile, whose acceleration jumps by Δa_b (and jerk by Δj_b) at its
    kinks t_b ∈ {0, t_end}: d/dt ∫ k(σ) a(t − σ) dσ = ∫ k j + Σ_b k(t − t_b) Δa_b, and once more
    ∫ k s + Σ_b (k Δj_b + k′ Δa_b). `sums` = `_blended_sin_axes(t, w, t_end, tau)` if already known
    (x and y share it)."""
    k_on, c_sum, s_sum, k_after = sums if sums is not None else _blended_sin_axes(t, w, t_end, tau)
    c_end, s_end = math.cos(w * t_end), math.sin(w * t_end)
    vw = v_peak / w
    p = vw * (k_on - c_sum) + vw * (1.0 - c_end) * k_after
    v = v_peak * s_sum
    a = v_peak * w * c_sum
    j = -v_peak * w * w * s_sum
    sn = -v_peak * w**3 * c_sum
    # jumps of the profile's acceleration and jerk at its two kinks
    for t_b, da, dj in ((0.0, v_peak * w, 0.0), (t_end, -v_peak * w * c_end, v_peak * w * w * s_end)):
        k, k1 = _blend_kernel(t - t_b, tau)
        j += k * da
        sn += k * dj + k1 * da
    return (p, v, a, j, sn)


@dataclass(frozen=True, slots=True)
class PaperTrack:
    """Table I's Track phase, velocities integrated from `start_pos_enu_m` (NOTES.md point 4).

    ẋ = vx sin(πt/T), ẏ = vy sin(πt/T), ż = max(0, vz sin(2πt/T)) for T = 6 s, with
    vx, vy, vz = 1, 0.5, 0.5 m/s: the carry is 2T/π·(vx, vy) ≈ (3.82, 1.91) m, up T vz/π ≈ 0.955 m.

    `blend_s` = τ > 0 (default 0 = the literal Table I profile) gives a DIFFERENT trajectory: the
    profile convolved with the jerk-limited kernel k(s) = (140/τ) u³(1 − u)³, u = s/τ, on [0, τ]
    (docs/sim1_tuning.md §4). Its acceleration steps at t = 0 and T and the ż kink at T/2 become
    smooth ramps of length τ (snap continuous); everything else is the same profile delayed by τ/2
    on average; the displacement (end point) is exactly the same (∫k = 1) and it ends at rest at
    T + τ (`duration_s` here is T; the trajectory's own duration is `duration_s + blend_s`). Allowed
    0 ≤ τ ≤ T/2.
    """

    start_pos_enu_m: Vec3
    table_duration_s: float = 6.0
    v_peak_m_s: Vec3 = (1.0, 0.5, 0.5)
    yaw_rad: float = 0.0
    target: str = "load"
    blend_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.blend_s <= 0.5 * self.table_duration_s:
            raise TrajectoryError("blend_s", f"must be in [0, duration_s/2 = {0.5 * self.table_duration_s:g}]"
                                  f", got {self.blend_s!r}")

    @property
    def duration_s(self) -> float:
        return self.table_duration_s + self.blend_s

    def sample(self, t_s: float) -> Reference:
        T = self.table_duration_s
        w = math.pi / T
        vp = self.v_peak_m_s
        # ż is positive on the first half only: a half period of sin(2wt) ending at T/2
        axes = ((vp[0], w, T), (vp[1], w, T), (vp[2], 2.0 * w, 0.5 * T))
        if self.blend_s > 0.0:
            tau = self.blend_s
            sums_xy = _blended_sin_axes(t_s, w, T, tau)  # x and y share w and the end time
            ax = _blended_axis(t_s, vp[0], w, T, tau, sums_xy)
            ay = _blended_axis(t_s, vp[1], w, T, tau, sums_xy)
            az = _blended_axis(t_s, vp[2], 2.0 * w, 0.5 * T, tau)
        else:
            ax, ay, az = (_sin_vel_axis(t_s, v, ww, te) for v, ww, te in axes)
        p0 = self.start_pos_enu_m
        d: Derivs = (
            (p0[0] + ax[0], p0[1] + ay[0], p0[2] + az[0]),
            (ax[1], ay[1], az[1]),
            (ax[2], ay[2], az[2]),
            (ax[3], ay[3], az[3]),
            (ax[4], ay[4], az[4]),
        )
        return _ref(t_s, d, self.yaw_rad, 0.0, self.target)


# ---------------------------------------------------------------------------------------------
# Waypoints

# s(τ) and its τ-derivatives for rest-to-rest blends on τ ∈ [0, 1]


def _min_jerk(u: float) -> tuple[float, float, float, float, float]:
    u2, u3 = u * u, u * u * u
    return (
        10 * u3 - 15 * u3 * u + 6 * u3 * u2,
        30 * u2 - 60 * u3 + 30 * u2 * u2,
        60 * u - 180 * u2 + 120 * u3,
        60 - 360 * u + 360 * u2,
        -360 + 720 * u,
    )


def _min_snap(u: float) -> tuple[float, float, float, float, float]:
    u2, u3, u4 = u * u, u * u * u, u**4
    return (
        35 * u4 - 84 * u4 * u + 70 * u4 * u2 - 20 * u4 * u3,
        140 * u3 - 420 * u4 + 420 * u4 * u - 140 * u4 * u2,
        420 * u2 - 1680 * u3 + 2100 * u4 - 840 * u4 * u,
        840 * u - 5040 * u2 + 8400 * u3 - 4200 * u4,
        840 - 10080 * u + 25200 * u2 - 16800 * u3,
    )


_BLENDS: dict[str, tuple[Callable[[float], tuple[float, float, float, float, float]], float]] = {
    "min_jerk": (_min_jerk, MIN_JERK_PEAK),
    "min_snap": (_min_snap, MIN_SNAP_PEAK),
}


@dataclass(frozen=True, slots=True)
class Waypoints:
    """Rest-to-rest segments start → points[0] → points[1] → …, each a straight blend.

    `kind` is "min_jerk" (quintic) or "min_snap" (septic). `durations_s[i]` is segment i's
    duration; `dwell_s` is an optional rest at each reached point. Yaw: fixed `yaw_rad`, or
    with `yaw_mode="segment"` the direction of each segment (constant within it; it jumps at
    the joins while at rest).
    """

    start_pos_enu_m: Vec3
    points_enu_m: tuple[Vec3, ...]
    durations_s: tuple[float, ...]
    kind: str = "min_snap"
    dwell_s: float = 0.0
    yaw_rad: float = 0.0
    yaw_mode: str = "fixed"
    target: str = "load"

    def __post_init__(self) -> None:
        if len(self.points_enu_m) != len(self.durations_s) or not self.points_enu_m:
            raise TrajectoryError("durations_s", "need one positive duration per waypoint")
        if self.kind not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {sorted(_BLENDS)}, got {self.kind!r}")
        if any(not d > 0 for d in self.durations_s):
            raise TrajectoryError("durations_s", "every duration must be > 0")

    @staticmethod
    def from_speed(
        start_pos_enu_m: Vec3,
        points_enu_m: Sequence[Vec3],
        speed_m_s: float,
        kind: str = "min_snap",
        min_duration_s: float = 0.5,
        **kw: Any,
    ) -> Waypoints:
        """Durations so that each segment's peak speed is `speed_m_s` (not below `min_duration_s`)."""
        if kind not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {sorted(_BLENDS)}, got {kind!r}")
        peak = _BLENDS[kind][1]
        durs = []
        prev = start_pos_enu_m
        for p in points_enu_m:
            dist = math.dist(prev, p)
            durs.append(max(min_duration_s, peak * dist / speed_m_s))
            prev = p
        return Waypoints(start_pos_enu_m, tuple(points_enu_m), tuple(durs), kind, **kw)

    @property
    def duration_s(self) -> float:
        return sum(self.durations_s) + self.dwell_s * len(self.durations_s)

    def _segment_yaw(self, i: int) -> float:
        if self.yaw_mode != "segment":
            return self.yaw_rad
        a = self.start_pos_enu_m if i == 0 else self.points_enu_m[i - 1]
        b = self.points_enu_m[i]
        dx, dy = b[0] - a[0], b[1] - a[1]
        if math.hypot(dx, dy) < 1e-9:
            return self.yaw_rad if i == 0 else self._segment_yaw(i - 1)
        return math.atan2(dy, dx)

    def sample(self, t_s: float) -> Reference:
        blend = _BLENDS[self.kind][0]
        if t_s <= 0.0:
            return _ref(t_s, _rest(self.start_pos_enu_m), self._segment_yaw(0), 0.0, self.target)
        t = t_s
        a = self.start_pos_enu_m
        for i, (b, dur) in enumerate(zip(self.points_enu_m, self.durations_s)):
            if t < dur:
                u = t / dur
                s = blend(u)
                delta = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
                d: Derivs = (
                    _add(a, _scale(s[0], delta)),
                    _scale(s[1] / dur, delta),
                    _scale(s[2] / dur**2, delta),
                    _scale(s[3] / dur**3, delta),
                    _scale(s[4] / dur**4, delta),
                )
                return _ref(t_s, d, self._segment_yaw(i), 0.0, self.target)
            t -= dur
            if t < self.dwell_s:
                return _ref(t_s, _rest(b), self._segment_yaw(i), 0.0, self.target)
            t -= self.dwell_s
            a = b
        return _ref(t_s, _rest(a), self._segment_yaw(len(self.points_enu_m) - 1), 0.0, self.target)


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


def _smoothstep7(x: float) -> tuple[float, float, float, float, float]:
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
            H, h, h1, h2, h3 = _smoothstep7(t / tr)
            return (w * tr * H, w * h, w * h1 / tr, w * h2 / tr**2, w * h3 / tr**3)
        if tr > 0.0 and t > T - tr:
            # mirror image of the ramp-up: θ(t) = θ_end − θ_up(T − t)
            H, h, h1, h2, h3 = _smoothstep7((T - t) / tr)
            return (w * (T - tr) - w * tr * H, w * h, -w * h1 / tr, w * h2 / tr**2, -w * h3 / tr**3)
        return (w * (t - 0.5 * tr), w, 0.0, 0.0, 0.0)

    def sample(self, t_s: float) -> Reference:
        th, s1, s2, s3, s4 = self._theta(t_s)
        f0, f1, f2, f3, f4 = self.path(th)
        p0 = self.start_pos_enu_m
        pos = _add(p0, f0)
        vel = _scale(s1, f1)
        acc = _add(_scale(s1 * s1, f2), _scale(s2, f1))
        jerk = _add(_add(_scale(s1**3, f3), _scale(3 * s1 * s2, f2)), _scale(s3, f1))
        snap = _add(
            _add(_scale(s1**4, f4), _scale(6 * s1 * s1 * s2, f3)),
            _add(_scale(3 * s2 * s2 + 4 * s1 * s3, f2), _scale(s4, f1)),
        )
        yaw, yaw_rate = self.yaw_rad, 0.0
        if self.yaw_mode == "tangent":
            # direction of f'(θ) (θ̇ ≥ 0, so it is the velocity direction whenever moving)
            n2 = f1[0] ** 2 + f1[1] ** 2
            if n2 > 1e-18:
                yaw = math.atan2(f1[1], f1[0])
                yaw_rate = (f1[0] * f2[1] - f1[1] * f2[0]) / n2 * s1
        return _ref(t_s, (pos, vel, acc, jerk, snap), yaw, yaw_rate, self.target)


# ---------------------------------------------------------------------------------------------
# Yaw blending


@dataclass(frozen=True, slots=True)
class YawBlend:
    """`inner` with its yaw reference blended in from `inner`'s start yaw + `delta_rad`: the yaw
    offset decays from delta_rad to 0 over `blend_s` with a min-snap profile, so a trajectory whose
    own yaw starts elsewhere (yaw_mode tangent) joins the previous yaw without a step."""

    inner: Trajectory
    delta_rad: float
    blend_s: float

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def sample(self, t_s: float) -> Reference:
        r = self.inner.sample(t_s)
        if t_s >= self.blend_s:
            return r
        u = max(0.0, t_s / self.blend_s)
        s0, s1, _, _, _ = _min_snap(u)
        return dataclasses.replace(
            r,
            yaw_rad=r.yaw_rad + self.delta_rad * (1.0 - s0),
            yaw_rate_rad_s=r.yaw_rate_rad_s - self.delta_rad * s1 / self.blend_s,
        )


def blend_yaw_from(traj: Trajectory, yaw_rad: float, max_rate_rad_s: float = 1.0) -> Trajectory:
    """`traj` starting at yaw `yaw_rad` (wrapped to the shorter way) and blending into its own yaw,
    with a peak extra yaw rate of `max_rate_rad_s` (blend at least 0.5 s); `traj` itself when its
    yaw already starts there."""
    delta = math.remainder(yaw_rad - traj.sample(0.0).yaw_rad, 2.0 * math.pi)
    if abs(delta) < 1e-9:
        return traj
    return YawBlend(traj, delta, max(0.5, MIN_SNAP_PEAK * abs(delta) / max_rate_rad_s))


# ---------------------------------------------------------------------------------------------
# Factory

TRAJECTORY_TYPES: dict[str, frozenset[str]] = {
    "paper_table1": frozenset({"duration_s", "v_peak_m_s", "blend_s"}),
    "hold": frozenset({"duration_s"}),
    "waypoints": frozenset(
        {"points_enu_m", "relative", "kind", "speed_m_s", "durations_s", "dwell_s", "yaw_mode"}
    ),
    "circle": frozenset({"radius_m", "period_s", "turns", "ramp_s", "heading_deg", "yaw_mode"}),
    "lemniscate": frozenset({"half_width_m", "period_s", "turns", "ramp_s", "heading_deg", "yaw_mode"}),
}


def _rotate_path(path: PathFn, heading_rad: float) -> PathFn:
    if heading_rad == 0.0:
        return path
    c, s = math.cos(heading_rad), math.sin(heading_rad)

    def f(th: float) -> Derivs:
        d = path(th)
        return tuple((c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]) for v in d)  # type: ignore[return-value]

    return f


def make_trajectory(
    kind: str,
    params: Mapping[str, Any],
    start_pos_enu_m: Vec3,
    start_yaw_rad: float = 0.0,
    target: str = "load",
) -> Trajectory:
    """Build a trajectory of `kind` starting exactly at `start_pos_enu_m`.

    Raises `TrajectoryError(field, message)` for unknown kinds, unknown or invalid parameters.
    Parameters (all optional unless said):
    - paper_table1: duration_s (6), v_peak_m_s ([1, 0.5, 0.5]), blend_s (0 = Table I literally;
      τ > 0, up to duration_s/2: the profile blended with the jerk-limited kernel, NOT the same
      trajectory, see PaperTrack).
    - hold: duration_s (5).
    - waypoints: points_enu_m (required, list of [x, y, z]), relative (false: absolute ENU;
      true: offsets from the start), kind (min_snap | min_jerk), speed_m_s (0.5, peak speed) or
      durations_s (one per point), dwell_s (0), yaw_mode (fixed | segment).
    - circle: radius_m (1), period_s (8), turns (1), ramp_s (2), heading_deg (0: centre at
      start + (−r, 0, 0), leaving the start heading +y, counter-clockwise seen from above; the
      whole figure rotated about the start by heading_deg), yaw_mode (fixed | tangent).
    - lemniscate: half_width_m (1), period_s (12), turns (1), ramp_s (2), heading_deg (0),
      yaw_mode (fixed | tangent).
    """
    if not isinstance(kind, str) or kind not in TRAJECTORY_TYPES:
        raise TrajectoryError(
            "type", f"unknown trajectory type {kind!r}; expected one of {', '.join(sorted(TRAJECTORY_TYPES))}"
        )
    for key in params:
        if key not in TRAJECTORY_TYPES[kind]:
            raise TrajectoryError(
                str(key),
                f"unknown parameter for {kind} (allowed: {', '.join(sorted(TRAJECTORY_TYPES[kind]))})",
            )
    p0 = start_pos_enu_m
    if kind == "paper_table1":
        return PaperTrack(
            p0,
            _positive(params.get("duration_s", 6.0), "duration_s"),
            _vec3(params.get("v_peak_m_s", [1.0, 0.5, 0.5]), "v_peak_m_s"),
            start_yaw_rad,
            target,
            _positive(params.get("blend_s", 0.0), "blend_s", allow_zero=True),
        )
    if kind == "hold":
        return Hold(
            p0, _positive(params.get("duration_s", 5.0), "duration_s", allow_zero=True), start_yaw_rad, target
        )
    if kind == "waypoints":
        if "points_enu_m" not in params:
            raise TrajectoryError("points_enu_m", "required for waypoints")
        raw = params["points_enu_m"]
        if isinstance(raw, str | bytes) or not isinstance(raw, Sequence) or not raw:
            raise TrajectoryError("points_enu_m", "expected a non-empty list of [x, y, z] points")
        pts = [_vec3(p, f"points_enu_m[{i}]") for i, p in enumerate(raw)]
        relative = params.get("relative", False)
        if not isinstance(relative, bool):
            raise TrajectoryError("relative", f"expected true or false, got {relative!r}")
        if relative:
            pts = [_add(p0, p) for p in pts]
        blend = params.get("kind", "min_snap")
        if not isinstance(blend, str) or blend not in _BLENDS:
            raise TrajectoryError("kind", f"must be one of {', '.join(sorted(_BLENDS))}, got {blend!r}")
        dwell = _positive(params.get("dwell_s", 0.0), "dwell_s", allow_zero=True)
        yaw_mode = params.get("yaw_mode", "fixed")
        if not isinstance(yaw_mode, str) or yaw_mode not in ("fixed", "segment"):
            raise TrajectoryError("yaw_mode", f"must be fixed or segment, got {yaw_mode!r}")
        if "durations_s" in params:
            if "speed_m_s" in params:
                raise TrajectoryError("durations_s", "give either durations_s or speed_m_s, not both")
            raw_d = params["durations_s"]
            if isinstance(raw_d, str | bytes) or not isinstance(raw_d, Sequence) or len(raw_d) != len(pts):
                raise TrajectoryError("durations_s", f"expected {len(pts)} durations, one per point")
            durs = tuple(_positive(d, f"durations_s[{i}]") for i, d in enumerate(raw_d))
            return Waypoints(p0, tuple(pts), durs, blend, dwell, start_yaw_rad, yaw_mode, target)
        speed = _positive(params.get("speed_m_s", 0.5), "speed_m_s")
        return Waypoints.from_speed(
            p0, pts, speed, blend, dwell_s=dwell, yaw_rad=start_yaw_rad, yaw_mode=yaw_mode, target=target
        )
    # circle / lemniscate
    period = _positive(params.get("period_s", 8.0 if kind == "circle" else 12.0), "period_s")
    turns = _positive(params.get("turns", 1.0), "turns")
    ramp = _positive(params.get("ramp_s", 2.0), "ramp_s", allow_zero=True)
    heading = math.radians(_number(params.get("heading_deg", 0.0), "heading_deg"))
    yaw_mode = params.get("yaw_mode", "fixed")
    if not isinstance(yaw_mode, str) or yaw_mode not in ("fixed", "tangent"):
        raise TrajectoryError("yaw_mode", f"must be fixed or tangent, got {yaw_mode!r}")
    if kind == "circle":
        path = circle_path(_positive(params.get("radius_m", 1.0), "radius_m"))
    else:
        path = lemniscate_path(_positive(params.get("half_width_m", 1.0), "half_width_m"))
    return PathTrajectory(
        p0, _rotate_path(path, heading), period, turns, ramp, start_yaw_rad, yaw_mode, target
    )
