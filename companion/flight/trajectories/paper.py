"""Table I's Raise and Track phases (`PaperRaise`, `PaperTrack`, literal or smoothed); see the
package docstring and NOTES.md point 4. Pure: no I/O.

The Track and Raise profiles' formulas are compiled (numba via companion.jit, sampled once per control
step); powers are written `x ** 3.0`, which numba leaves to the C library's pow as CPython's
`x**3` does (an integer exponent would be unrolled into products, a different last bit); Raise's
ω³ and ω⁴ are taken once, by Python."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from companion.flight.trajectories.base import (
    Derivs,
    TrajectoryError,
    Window,
    make_reference,
    put_pva,
)
from companion.jit import jit
from companion.model.state import Reference, Vec3

# ---------------------------------------------------------------------------------------------
# Table I

_Z3 = (0.0, 0.0, 0.0)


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
    _k: npt.NDArray[np.float64] = field(init=False, repr=False, compare=False)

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

    def __post_init__(self) -> None:
        # the compiled profile's numbers, once: start, climb, T, ω = π/T, a = climb/2 and ω³, ω⁴
        # (powers by Python: numba would take them by products, another last bit)
        w = math.pi / self.duration_s
        k = np.array((*self.start_pos_enu_m, self.climb_m, self.duration_s, w, 0.5 * self.climb_m,
                      w**3, w**4), np.float64)
        object.__setattr__(self, "_k", k)

    @property
    def kernel_numbers(self) -> npt.NDArray[np.float64]:
        """The numbers `_raise_derivs` takes (what a compiled caller samples it with)."""
        return self._k

    def _derivs(self, t: float) -> Derivs:
        return _raise_derivs(t, self._k)

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        return make_reference(t_s if stamp_s is None else stamp_s, self._derivs(t_s), self.yaw_rad, 0.0,
                              self.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        _raise_pva(t_s, offsets_s, i, j, t0_s, self._k, out)


@jit
def _raise_derivs(t: float, k: npt.NDArray[np.float64]) -> Derivs:
    """`PaperRaise`'s position and derivatives at its local time t (k: its numbers, __post_init__)."""
    x0, y0, z0, climb_m, duration_s = float(k[0]), float(k[1]), float(k[2]), float(k[3]), float(k[4])
    if t <= 0.0:
        return ((x0, y0, z0), _Z3, _Z3, _Z3, _Z3)
    if t >= duration_s:
        return ((x0, y0, z0 + climb_m), _Z3, _Z3, _Z3, _Z3)
    w, a, w3, w4 = float(k[5]), float(k[6]), float(k[7]), float(k[8])
    c, s = math.cos(w * t), math.sin(w * t)
    return (
        (x0, y0, z0 + a * (1.0 - c)),
        (0.0, 0.0, a * w * s),
        (0.0, 0.0, a * w * w * c),
        (0.0, 0.0, -a * w3 * s),
        (0.0, 0.0, -a * w4 * c),
    )


@jit
def _raise_pva(t_s: float, offs: Window, i: int, j: int, t0_s: float, k: npt.NDArray[np.float64],
               out: Window) -> None:
    """`PaperRaise.fill_pva`'s rows from `_raise_derivs`."""
    for n in range(i, j):
        x = (t_s + offs[n]) - t0_s
        d = _raise_derivs(x if x > 0.0 else 0.0, k)  # max(0.0, x)
        put_pva(out, n, d)


_Axis = tuple[float, float, float, float, float]


@jit
def _sin_vel_axis(t: float, v_peak: float, w: float, t_end: float) -> _Axis:
    """Axis with velocity v_peak sin(w t) on [0, t_end] (then rest): (p − p0, v, a, j, s)."""
    if t <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    if t >= t_end:
        return (v_peak / w * (1.0 - math.cos(w * t_end)), 0.0, 0.0, 0.0, 0.0)
    c, s = math.cos(w * t), math.sin(w * t)
    return (v_peak / w * (1.0 - c), v_peak * s, v_peak * w * c, -v_peak * w * w * s, -v_peak * w ** 3.0 * c)


# Gauss–Legendre nodes/weights on [0, 1] (16 points): exact for polynomials to degree 31, so for the
# kernel (degree 6) times a sinusoid over a smooth piece it is exact to rounding for the blend lengths
# allowed (phase span ≤ π per piece)
_GL_X, _GL_WX = np.polynomial.legendre.leggauss(16)
_GL_U = tuple(float(x) for x in (_GL_X + 1.0) / 2.0)
_GL_W = tuple(float(x) for x in _GL_WX / 2.0)
_GL_N = len(_GL_U)


@jit
def _blend_kernel(s: float, tau: float, tau2: float) -> tuple[float, float]:
    """k(s) = (140/τ) u³(1 − u)³, u = s/τ, on [0, τ] (∫k = 1; k, k′, k″ vanish at both ends) and k′(s);
    `tau2` = τ**2 (computed by Python: numba would square by a product, another last bit)."""
    if s <= 0.0 or s >= tau:
        return 0.0, 0.0
    u = s / tau
    v = 1.0 - u
    return (140.0 / tau * u ** 3.0 * v ** 3.0,
            140.0 / tau2 * (3.0 * u * u * v ** 3.0 - 3.0 * u ** 3.0 * v * v))


@jit
def _blend_cdf(s: float, tau: float) -> float:
    """∫₀^s k: the septic smoothstep 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷ of u = s/τ (0 before, 1 after)."""
    x = s / tau
    x = x if x > 0.0 else 0.0  # Python's max(0.0, x) and min(1.0, x), the first on a tie
    u = x if x < 1.0 else 1.0
    u4: float = u ** 4.0  # (typed: float ** float is Any to mypy)
    return u4 * (35.0 + u * (-84.0 + u * (70.0 - 20.0 * u)))


@jit
def _blended_sin_axes(t: float, w: float, t_end: float, tau: float) -> tuple[float, float, float, float]:
    """Kernel sums for an axis with velocity V sin(w t') on [0, t_end] (rest before and after):
    K_on = ∫k, C = ∫k cos(w(t − σ)), S = ∫k sin(w(t − σ)) over the σ ∈ [0, τ] where 0 < t − σ < t_end
    (one smooth piece: 16-point Gauss–Legendre, exact to rounding), and K_after = ∫k over the σ
    where t − σ ≥ t_end (analytic)."""
    lo = t - t_end if t - t_end > 0.0 else 0.0  # Python's max(0.0, t − t_end), min(τ, t)
    hi = t if t < tau else tau
    k_on = c_sum = s_sum = 0.0
    if hi > lo:
        span = hi - lo
        for i in range(_GL_N):
            sig = lo + _GL_U[i] * span
            x = sig / tau
            kw = 140.0 * x ** 3.0 * (1.0 - x) ** 3.0 * _GL_W[i] * span / tau
            ph = w * (t - sig)
            k_on += kw
            c_sum += kw * math.cos(ph)
            s_sum += kw * math.sin(ph)
    return k_on, c_sum, s_sum, _blend_cdf(t - t_end, tau)


@jit
def _blended_axis(
    t: float,
    v_peak: float,
    w: float,
    t_end: float,
    tau: float,
    tau2: float,
    sums: tuple[float, float, float, float],
) -> _Axis:
    """`_sin_vel_axis` convolved with the blend kernel: (p − p0, v, a, j, s)(t) = ∫₀^τ k(σ) f(t − σ) dσ.

    Position, velocity and acceleration are continuous in the Table I profile, so their blends are
    the kernel integral of the profile's own analytic p, v, a: on the moving piece p − p0 =
    (V/w)(1 − cos), v = V sin, a = V w cos, after it p − p0 = (V/w)(1 − cos(w t_end)). Jerk and snap:
    the derivatives fall on the profile, whose acceleration jumps by Δa_b (and jerk by Δj_b) at its
    kinks t_b ∈ {0, t_end}: d/dt ∫ k(σ) a(t − σ) dσ = ∫ k j + Σ_b k(t − t_b) Δa_b, and once more
    ∫ k s + Σ_b (k Δj_b + k′ Δa_b). `sums` = `_blended_sin_axes(t, w, t_end, tau)` (x and y share
    it)."""
    k_on, c_sum, s_sum, k_after = sums
    c_end, s_end = math.cos(w * t_end), math.sin(w * t_end)
    vw = v_peak / w
    p = vw * (k_on - c_sum) + vw * (1.0 - c_end) * k_after
    v = v_peak * s_sum
    a = v_peak * w * c_sum
    j = -v_peak * w * w * s_sum
    sn = -v_peak * w ** 3.0 * c_sum
    # jumps of the profile's acceleration and jerk at its two kinks, t_b = 0 and t_end
    k, k1 = _blend_kernel(t - 0.0, tau, tau2)
    da = v_peak * w
    j += k * da
    sn += k * 0.0 + k1 * da
    k, k1 = _blend_kernel(t - t_end, tau, tau2)
    da, dj = -v_peak * w * c_end, v_peak * w * w * s_end
    j += k * da
    sn += k * dj + k1 * da
    return (p, v, a, j, sn)


# PaperTrack's numbers for the compiled sample, in one array (one argument, not nine): T, the
# peak velocities, the start point, τ and τ**2 (squared by Python: numba would square by a
# product, another last bit)
_TRACK_LEN = 9


@jit
def _track_derivs(t: float, k: npt.NDArray[np.float64]) -> Derivs:
    """`PaperTrack`'s position and derivatives at its local time t (k: its `_TRACK_LEN` numbers)."""
    T, vx, vy, vz = float(k[0]), float(k[1]), float(k[2]), float(k[3])
    x0, y0, z0, blend_s, blend2_s2 = float(k[4]), float(k[5]), float(k[6]), float(k[7]), float(k[8])
    w = math.pi / T
    # ż is positive on the first half only: a half period of sin(2wt) ending at T/2
    if blend_s > 0.0:
        tau = blend_s
        sums_xy = _blended_sin_axes(t, w, T, tau)  # x and y share w and the end time
        ax = _blended_axis(t, vx, w, T, tau, blend2_s2, sums_xy)
        ay = _blended_axis(t, vy, w, T, tau, blend2_s2, sums_xy)
        sums_z = _blended_sin_axes(t, 2.0 * w, 0.5 * T, tau)
        az = _blended_axis(t, vz, 2.0 * w, 0.5 * T, tau, blend2_s2, sums_z)
    else:
        ax = _sin_vel_axis(t, vx, w, T)
        ay = _sin_vel_axis(t, vy, w, T)
        az = _sin_vel_axis(t, vz, 2.0 * w, 0.5 * T)
    return (
        (x0 + ax[0], y0 + ay[0], z0 + az[0]),
        (ax[1], ay[1], az[1]),
        (ax[2], ay[2], az[2]),
        (ax[3], ay[3], az[3]),
        (ax[4], ay[4], az[4]),
    )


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
    # derived once (a sample per control step): the trajectory's own duration T + τ, and the
    # numbers of the compiled sample
    duration_s: float = field(init=False, repr=False, compare=False)
    _k: npt.NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.blend_s <= 0.5 * self.table_duration_s:
            raise TrajectoryError(
                "blend_s",
                f"must be in [0, duration_s/2 = {0.5 * self.table_duration_s:g}], got {self.blend_s!r}",
            )
        tau = self.blend_s
        k = np.array((self.table_duration_s, *self.v_peak_m_s, *self.start_pos_enu_m, tau, tau**2),
                     np.float64)
        assert k.shape == (_TRACK_LEN,)
        object.__setattr__(self, "duration_s", self.table_duration_s + self.blend_s)
        object.__setattr__(self, "_k", k)

    @property
    def kernel_numbers(self) -> npt.NDArray[np.float64]:
        """The numbers `_track_derivs` takes (what a compiled caller samples it with)."""
        return self._k

    def sample(self, t_s: float, stamp_s: float | None = None) -> Reference:
        p, v, acc, j, sn = _track_derivs(t_s, self._k)
        st = t_s if stamp_s is None else stamp_s
        return Reference(st, p, v, acc, j, sn, self.yaw_rad, 0.0, self.target)

    def fill_pva(self, t_s: float, offsets_s: Window, i: int, j: int, t0_s: float, out: Window) -> None:
        _track_pva(t_s, offsets_s, i, j, t0_s, self._k, out)


@jit
def _track_pva(t_s: float, offs: Window, i: int, j: int, t0_s: float, k: npt.NDArray[np.float64],
               out: Window) -> None:
    """`PaperTrack.fill_pva`'s rows from `_track_derivs`."""
    for n in range(i, j):
        x = (t_s + offs[n]) - t0_s
        d = _track_derivs(x if x > 0.0 else 0.0, k)  # max(0.0, x): 0.0 for x ≤ 0 and NaN, as Python's
        put_pva(out, n, d)


def warm_up() -> None:
    """Compile (or load from numba's cache) the Track and Raise profiles (Track literal and
    smoothed) and their preview-window fills."""
    offs, out = np.zeros(2), np.empty((2, 9))
    for blend_s in (0.0, 1.0):
        PaperTrack((0.0, 0.0, 0.0), blend_s=blend_s).sample(1.0)
        PaperTrack((0.0, 0.0, 0.0), blend_s=blend_s).fill_pva(1.0, offs, 0, 2, 0.0, out)
    raise_ = PaperRaise((0.0, 0.0, 0.0), 1.0)
    raise_.sample(1.0)
    raise_.fill_pva(1.0, offs, 0, 2, 0.0, out)
