"""Integral action with anti-windup: an online estimate of the thrust scale (hover thrust) and of
a constant horizontal force (wind, an unmodelled load mass), shared by a family's pose and load
controllers.

Pure core, plain floats. The estimate is a property of the vehicle, not of the flight mode, so one
`BiasEstimate` is shared by the pose (slack cable) and load (taut cable) wrappers and survives the
hand-over between them; each wrapper's `reset()` only restarts its integration clock.

The estimate enters as an acceleration offset added to the reference's feed-forward, so every
controller (DQ or geometric) gets the same correction through the same input:
  vertical:   thrust ×= (1 + σ),   σ̇ = −k_i clip(e_z)/g        (σ: the thrust shortfall as a
                                                                   fraction, i.e. the inverse thrust
                                                                   scale − 1, the same in both modes)
  horizontal: a_xy += f_xy / m,   ḟ_xy = −k_i m clip(e_xy)     (f: a force, N, so it carries over
                                                                   from m_v to m_v + m_l unchanged)
with e the tracked body's position error (UAV in pose modes, load in taut ones) and m that mode's
mass. With `observer_rad_s` > 0 (default) f_xy comes instead from a momentum observer,
p̂̇ = F + d̂, d̂ = L (p − p̂), f = −d̂ (p: horizontal momentum of the UAV, or of UAV + load when taut;
F: the horizontal thrust the scale estimate says is delivered), and on a taut cable it is
cancelled inside the load law's UAV force (`set_uav_force_ff`), not through the reference. The
integral's offset derivatives (−k_i clip(e) and −k_i ė inside the clip) are added to the jerk and
snap so the laws that differentiate their commanded force see a consistent reference (the
observer's filtered estimate is not differentiated).

Closed loop per axis: e⃛ + k_v ë + k_p ė + k_i e = 0, stable iff k_i < k_p k_v; k_i = ratio·k_p k_v
with 0 < ratio < 1 (default 0.1: measured on paper_sim1, 0.3 gives a 1.5× Track rms).
Anti-windup: the integrand is the error clipped to
`error_clip_m` (bounded rate during large transients such as a Setup move) and the state is
clamped (|σ| ≤ max_thrust_frac, |f_xy/m| ≤ max_horizontal_m_s2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control.base import (
    AcceptsForceFeedforward,
    AcceptsReferenceOffset,
    Controller,
    EstimateArrays,
    FusesEstimate,
    offset_reference,
    with_estimate,
)
from companion.control.estimation_kernels import estimate_k, estimate_thrust_k
from companion.model.state import ZERO3, CargoState, Command, Reference, Vec3

__all__ = ["BiasEstimate", "EstimationOptions", "IntegralController"]


@dataclass(frozen=True, slots=True)
class EstimationOptions:
    """Integral-action settings (see the module docstring)."""

    ki_ratio: float = 0.1
    error_clip_m: float = 0.05
    max_thrust_frac: float = 0.6
    max_horizontal_m_s2: float = 1.0
    # > 0: the horizontal force comes from a momentum observer of this bandwidth instead of the
    # integral (see the module docstring); 0: integral action on x, y as on z
    observer_rad_s: float = 2.0

    def __post_init__(self) -> None:
        if not 0.0 < self.ki_ratio < 1.0:
            raise ValueError(f"ki_ratio must be in (0, 1) (stability: k_i < k_p k_v), got {self.ki_ratio}")
        if self.observer_rad_s < 0.0:
            raise ValueError(f"observer_rad_s must be ≥ 0, got {self.observer_rad_s}")
        for name in ("error_clip_m", "max_thrust_frac", "max_horizontal_m_s2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class BiasEstimate:
    """The shared estimate: σ (vertical, fraction of the weight) and f_xy (horizontal force, N),
    held in `x` = [σ, f_x, f_y], the float64 array the kernels update in place."""

    def __init__(self) -> None:
        self.x = np.zeros(3, dtype=np.float64)

    @property
    def sigma(self) -> float:
        return float(self.x[0])

    @property
    def force_xy_n(self) -> tuple[float, float]:
        return (float(self.x[1]), float(self.x[2]))

    def reset(self) -> None:
        self.x[:] = 0.0  # in place: the wrappers hold this array


class IntegralController:
    """Wraps a controller with the integral action above. `kp`, `kv` are the wrapped controller's
    position-loop gains in acceleration units (ωn², 2ζωn per axis), `mass_kg` the mass it moves
    (m_v for the pose controller, m_v + m_l for the load one).

    A wrapped law that fuses the estimate (companion.control.base.FusesEstimate: the project's
    laws, with or without preview) runs the whole step as one compiled call; any other controller
    gets the estimate's kernel, then its `command_parts` (or `update` of the offset reference)."""

    def __init__(self, inner: Controller, kp: Vec3, kv: Vec3, mass_kg: float, g_m_s2: float,
                 estimate: BiasEstimate, options: EstimationOptions | None = None,
                 m_v_kg: float | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        # checked once: a runtime Protocol check costs more than the whole wrapper
        self._law_ff = inner if isinstance(inner, AcceptsForceFeedforward) else None
        # a law that takes the reference offsets directly (no Reference built per step)
        self._offset = inner if isinstance(inner, AcceptsReferenceOffset) else None
        fused = inner if isinstance(inner, FusesEstimate) and inner.fused_target is not None else None
        self._fused_target = fused.fused_target if fused is not None else None
        self._fused = fused.update_estimated if fused is not None else None
        self.options = options if options is not None else EstimationOptions()
        r = self.options.ki_ratio
        self.ki = (r * kp[0] * kv[0], r * kp[1] * kv[1], r * kp[2] * kv[2])
        self.mass_kg = mass_kg
        self.m_v_kg = mass_kg if m_v_kg is None else m_v_kg
        self.g = g_m_s2
        self.estimate = estimate
        o = self.options
        # the kernels' constants and this wrapper's own state (layouts: companion.control.estimation_kernels)
        consts = np.array((o.observer_rad_s, o.error_clip_m, o.max_thrust_frac, o.max_horizontal_m_s2,
                           self.mass_kg, self.m_v_kg, self.g, *self.ki), dtype=np.float64)
        self._own = np.zeros(7, dtype=np.float64)
        self._est: EstimateArrays = (consts, estimate.x, self._own)
        self._observer_at_uav = o.observer_rad_s > 0.0 and self._law_ff is not None
        # the fused path's `at_uav` (its target is fixed): a load law cancels the observed force
        self._fused_at_uav = self._observer_at_uav and self._fused_target != "uav"

    def fused_kernel(self) -> tuple[Controller, EstimateArrays, bool, str] | None:
        """(the wrapped law, the estimate's arrays, at_uav, the reference target) when a step on a
        reference of that target is the law's one fused call (`update_estimated(state, ref, est,
        at_uav)`), else None: what a compiled caller needs to take that step itself."""
        if self._fused is None or self._fused_target is None:
            return None
        return self.inner, self._est, self._fused_at_uav, self._fused_target

    def reset(self) -> None:
        """A fresh integration clock and observer (the estimate itself carries over; the last
        commanded thrust is kept, it is the observer's input once it restarts)."""
        self.inner.reset()
        self._own[1] = 0.0
        self._own[4] = 0.0

    def update(self, state: CargoState, ref: Reference) -> Command:
        fused = self._fused
        if fused is not None and ref.target == self._fused_target:
            return fused(state, ref, self._est, self._fused_at_uav)
        uav = ref.target == "uav"
        # taut cable: the observed force acts on the UAV, so it is cancelled in the law's UAV force
        # (before attitude, thrust and torque), not through the cable direction, which would tilt
        # the cable and pull the load aside
        at_uav = self._observer_at_uav and not uav
        if uav:
            pos, vel = state.uav_pos_enu_m, state.uav_vel_enu_m_s
        else:
            pos, vel = state.load_pos_enu_m, state.load_vel_enu_m_s
        consts, shared, own = self._est
        rp, rv = ref.pos_enu_m, ref.vel_enu_m_s
        vu, vl = state.uav_vel_enu_m_s, state.load_vel_enu_m_s
        sigma, fx, fy, ax, ay, jx, jy, sx, sy = estimate_k(
            consts, shared, own, state.t_s, uav, at_uav, pos[0], pos[1], pos[2], rp[0], rp[1], rp[2], vel[0],
            vel[1], rv[0], rv[1], vu[0], vu[1], vl[0], vl[1])
        if self._law_ff is not None:
            self._law_ff.set_uav_force_ff((fx, fy, 0.0) if at_uav else ZERO3)
        acc_off, jerk_off, snap_off = (ax, ay, 0.0), (jx, jy, 0.0), (sx, sy, 0.0)
        if self._offset is not None:
            parts = self._offset.command_parts(state, ref, acc_off, jerk_off, snap_off)
            q, thrust_raw, rates, tau, debug = parts
        else:
            cmd = self.inner.update(state, offset_reference(ref, acc_off, jerk_off, snap_off))
            q, thrust_raw = cmd.quat_wxyz, cmd.thrust_n
            rates, tau = cmd.body_rate_ff_flu_rad_s, cmd.torque_flu_nm
            debug = cmd.debug  # a fresh dict of this call's command: extended, not copied
        return Command(q, estimate_thrust_k(own, sigma, thrust_raw, *state.uav_quat_wxyz), rates, tau,
                       with_estimate(debug, (), sigma, fx, fy))
