"""Preview: track a zero-lag smoothing of the known future reference instead of the reference itself.

Pure core, plain floats. An acceleration step in the reference demands an instant cable tilt
(3.2° on the Table I profile) that no finite-bandwidth loop can give; with the reference known
ahead, the controller can start tilting before the step. `PreviewController` feeds its wrapped
controller r̃(t) = ∫ k(s) r(t + s) ds over s ∈ [−h, h], h = horizon/2, with the triweight kernel
k(s) = (35/32h)(1 − (s/h)²)³ (C², symmetric, so r̃ = r for references polynomial up to degree 1 and
the bias is ≈ ½ var(k) r̈ with var(k) = h²/9). Position, velocity and acceleration are smoothed
with k; jerk and snap come from differentiating the kernel, j̃ = −∫ k′ a, s̃ = ∫ k″ a, so a step in a
(whose jerk is a Dirac the samples never see) still gives a consistent, bounded feed-forward.

The future reference comes from a `source(t_abs) → Reference` set with `set_source` by whoever
plans the flight (the mode machine knows its next phases), and, where the planner has it, a
`window(t, offsets, target)` giving the same samples' position, velocity and acceleration as rows
of an array (`ModeMachine.planned_window`: no Reference per sample, the trajectories' compiled
profiles filling it). Either way the weighted sums are one compiled function, in the order of the
samples, so both give the same r̃ to the last bit. Without a source, when a sample targets
another body (a slack/taut hand-over inside the window) or when the source disagrees with the
reference given at t by more than `SOURCE_TOL_M` (the plan changed, e.g. an abort), the controller
flies the reference unchanged: preview never replaces what the mode machine commands.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from companion.control.base import (
    AcceptsForceFeedforward,
    AcceptsReferenceOffset,
    CommandParts,
    Controller,
    DebugEntries,
    EstimateArrays,
    FusesEstimate,
    offset_reference,
)
from companion.jit import jit
from companion.model.state import CargoState, Command, Reference, Vec3

__all__ = ["SOURCE_TOL_M", "PreviewController", "WindowSource", "kernel_weights", "warm_up"]

SOURCE_TOL_M = 1e-3

ReferenceSource = Callable[[float], Reference]
Rows = npt.NDArray[np.float64]
# (t, offsets, target) → rows (position, velocity, acceleration) of source(t + offset), or None
# when a sample targets another body than `target`
WindowSource = Callable[[float, Rows, str], Rows | None]


Weights = tuple[float, ...]


def kernel_weights(half_width_s: float, n: int) -> tuple[Weights, Weights, Weights, Weights]:
    """(offsets s_i, w_i, w′_i, w″_i): midpoint quadrature of k, −k′ and k″ on [−h, h], with Σw = 1
    and the derivative weights scaled by the same normalisation."""
    h = half_width_s
    ds = 2.0 * h / n
    offs = tuple(-h + (i + 0.5) * ds for i in range(n))
    k0, k1, k2 = [], [], []
    for s in offs:
        u = s / h
        b = 1.0 - u * u
        k0.append(b ** 3)
        k1.append(6.0 * u * b * b / h)            # −k′(s) ∝ −d/ds (1−u²)³ = 6u(1−u²)²/h
        k2.append((-6.0 * b * b + 24.0 * u * u * b) / (h * h))  # k″ ∝ d²/ds² (1−u²)³
    norm = sum(k0)
    return (offs, tuple(x / norm for x in k0), tuple(x / (norm * ds) * ds for x in k1),
            tuple(x / (norm * ds) * ds for x in k2))


class PreviewController:
    """Wraps a load controller; see the module docstring. `horizon_s` = 2h, the window width."""

    def __init__(self, inner: Controller, horizon_s: float, n_points: int = 24) -> None:
        if not horizon_s > 0.0 or n_points < 4:
            raise ValueError(f"preview needs horizon_s > 0 and n_points ≥ 4, got {horizon_s}, {n_points}")
        self.inner = inner
        self.name = inner.name
        self._law_ff = inner if isinstance(inner, AcceptsForceFeedforward) else None
        self._parts = inner if isinstance(inner, AcceptsReferenceOffset) else None
        fused = inner if isinstance(inner, FusesEstimate) and inner.fused_target is not None else None
        self._fused = fused
        # integral action over preview fuses with the law when the law does
        self.fused_target = fused.fused_target if fused is not None else None
        self.horizon_s = horizon_s
        self._offs, self._w0, self._w1, self._w2 = kernel_weights(0.5 * horizon_s, n_points)
        self._offs_a = np.array(self._offs)
        self._w0a, self._w1a, self._w2a = np.array(self._w0), np.array(self._w1), np.array(self._w2)
        self._source: ReferenceSource | None = None
        self._window: WindowSource | None = None

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        """Forwarded to the wrapped law (companion.control.estimation)."""
        if self._law_ff is not None:
            self._law_ff.set_uav_force_ff(force_enu_n)

    def set_source(self, source: ReferenceSource | None, window: WindowSource | None = None) -> None:
        """The planned reference; `window` (optional) its samples over the preview's window at
        once, the same numbers as `source` (see the module docstring)."""
        self._source = source
        self._window = window if source is not None else None

    def reset(self) -> None:
        self.inner.reset()

    def smoothed(self, ref: Reference) -> Reference | None:
        """r̃ at ref.t_s, or None when preview does not apply (see the module docstring)."""
        src = self._source
        if src is None:
            return None
        now = src(ref.t_s)
        np_, rp_ = now.pos_enu_m, ref.pos_enu_m
        gap = max(abs(np_[0] - rp_[0]), abs(np_[1] - rp_[1]), abs(np_[2] - rp_[2]))
        if now.target != ref.target or gap > SOURCE_TOL_M:
            return None
        t, target = ref.t_s, ref.target
        window = self._window
        rows = window(t, self._offs_a, target) if window is not None else self._sampled(src, t, target)
        if rows is None:
            return None
        o = _smoothed_sums(rows, self._w0a, self._w1a, self._w2a)
        return Reference(t, (o[0], o[1], o[2]), (o[3], o[4], o[5]), (o[6], o[7], o[8]), (o[9], o[10], o[11]),
                         (o[12], o[13], o[14]), ref.yaw_rad, ref.yaw_rate_rad_s, target)

    def _sampled(self, src: ReferenceSource, t: float, target: str) -> Rows | None:
        """The window's rows from the source, sample by sample (a source without a window)."""
        vals: list[float] = []
        for off in self._offs:
            r = src(t + off)
            if r.target != target:
                return None
            vals += r.pos_enu_m
            vals += r.vel_enu_m_s
            vals += r.acc_enu_m_s2
        return np.array(vals).reshape(len(self._offs), 9)

    def update(self, state: CargoState, ref: Reference) -> Command:
        r = self.smoothed(ref)
        cmd = self.inner.update(state, ref if r is None else r)
        cmd.debug["preview_on"] = 0.0 if r is None else 1.0  # this call's fresh dict
        return cmd

    def update_estimated(self, state: CargoState, ref: Reference, est: EstimateArrays, at_uav: bool,
                         flown: Reference | None = None, extra: DebugEntries = ()) -> Command:
        """The wrapped law's fused step (companion.control.base.FusesEstimate) flying r̃ (or ref)
        while the integral tracks ref: its offsets correct the smoothed reference, they are not
        smoothed away."""
        assert self._fused is not None, "update_estimated of a preview over a law that does not fuse"
        base = ref if flown is None else flown
        r = self.smoothed(base)
        return self._fused.update_estimated(state, ref, est, at_uav, base if r is None else r,
                                            (("preview_on", 0.0 if r is None else 1.0), *extra))

    def command_parts(self, state: CargoState, ref: Reference, acc_off: Vec3, jerk_off: Vec3,
                      snap_off: Vec3) -> CommandParts:
        """The wrapped law's command fields for r̃ (or ref) with the offsets added to its
        acceleration, jerk and snap (integral action: the offsets correct the smoothed reference,
        they are not smoothed away)."""
        r = self.smoothed(ref)
        use = ref if r is None else r
        if self._parts is not None:
            parts = self._parts.command_parts(state, use, acc_off, jerk_off, snap_off)
        else:
            cmd = self.inner.update(state, offset_reference(use, acc_off, jerk_off, snap_off))
            parts = (cmd.quat_wxyz, cmd.thrust_n, cmd.body_rate_ff_flu_rad_s, cmd.torque_flu_nm, cmd.debug)
        parts[4]["preview_on"] = 0.0 if r is None else 1.0  # this call's fresh dict
        return parts


_Sums = tuple[float, float, float, float, float, float, float, float, float, float, float, float, float,
              float, float]


@jit
def _smoothed_sums(rows: Rows, w0: Rows, w1: Rows, w2: Rows) -> _Sums:
    """Σ w0·p, Σ w0·v, Σ w0·a, Σ w1·a (jerk), Σ w2·a (snap), per axis, summed in the samples'
    order (every partial sum rounds as the written-out Python loop did)."""
    p0 = p1 = p2 = v0 = v1 = v2 = a0 = a1 = a2 = j0 = j1 = j2 = s0 = s1 = s2 = 0.0
    for k in range(rows.shape[0]):
        c0, c1, c2 = w0[k], w1[k], w2[k]
        p0 += c0 * rows[k, 0]
        p1 += c0 * rows[k, 1]
        p2 += c0 * rows[k, 2]
        v0 += c0 * rows[k, 3]
        v1 += c0 * rows[k, 4]
        v2 += c0 * rows[k, 5]
        a0 += c0 * rows[k, 6]
        a1 += c0 * rows[k, 7]
        a2 += c0 * rows[k, 8]
        j0 += c1 * rows[k, 6]
        j1 += c1 * rows[k, 7]
        j2 += c1 * rows[k, 8]
        s0 += c2 * rows[k, 6]
        s1 += c2 * rows[k, 7]
        s2 += c2 * rows[k, 8]
    return (p0, p1, p2, v0, v1, v2, a0, a1, a2, j0, j1, j2, s0, s1, s2)


def warm_up() -> None:
    """Compile (or load from numba's cache) the window's sums."""
    z = np.zeros(4)
    _smoothed_sums(np.zeros((4, 9)), z, z, z)
