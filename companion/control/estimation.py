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
mass. The horizontal offset's derivatives (−k_i clip(e) and −k_i ė inside the clip) are added to the jerk and
snap so the laws that differentiate their commanded force see a consistent reference.

Closed loop per axis: e⃛ + k_v ë + k_p ė + k_i e = 0, stable iff k_i < k_p k_v; k_i = ratio·k_p k_v
with 0 < ratio < 1 (default 0.1: measured on paper_sim1, 0.3 gives a 1.5× Track rms).
Anti-windup: the integrand is the error clipped to
`error_clip_m` (bounded rate during large transients such as a Setup move) and the state is
clamped (|σ| ≤ max_thrust_frac, |f_xy/m| ≤ max_horizontal_m_s2).
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.control.base import Controller
from companion.model.state import CargoState, Command, Reference, Vec3

__all__ = ["BiasEstimate", "EstimationOptions", "IntegralController"]


@dataclass(frozen=True, slots=True)
class EstimationOptions:
    """Integral-action settings (see the module docstring)."""

    ki_ratio: float = 0.1
    error_clip_m: float = 0.05
    max_thrust_frac: float = 0.6
    max_horizontal_m_s2: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.ki_ratio < 1.0:
            raise ValueError(f"ki_ratio must be in (0, 1) (stability: k_i < k_p k_v), got {self.ki_ratio}")
        for name in ("error_clip_m", "max_thrust_frac", "max_horizontal_m_s2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


class BiasEstimate:
    """The shared estimate: σ (vertical, fraction of the weight) and f_xy (horizontal force, N)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.sigma = 0.0
        self.force_xy_n = (0.0, 0.0)


def _clip(x: float, c: float) -> float:
    return c if x > c else (-c if x < -c else x)


class IntegralController:
    """Wraps a controller with the integral action above. `kp`, `kv` are the wrapped controller's
    position-loop gains in acceleration units (ωn², 2ζωn per axis), `mass_kg` the mass it moves
    (m_v for the pose controller, m_v + m_l for the load one)."""

    def __init__(self, inner: Controller, kp: Vec3, kv: Vec3, mass_kg: float, g_m_s2: float,
                 estimate: BiasEstimate, options: EstimationOptions | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        self.options = options if options is not None else EstimationOptions()
        r = self.options.ki_ratio
        self.ki = (r * kp[0] * kv[0], r * kp[1] * kv[1], r * kp[2] * kv[2])
        self.mass_kg = mass_kg
        self.g = g_m_s2
        self.estimate = estimate
        self._t_last: float | None = None

    def reset(self) -> None:
        self.inner.reset()
        self._t_last = None

    def update(self, state: CargoState, ref: Reference) -> Command:
        o, est, m, g, ki = self.options, self.estimate, self.mass_kg, self.g, self.ki
        if ref.target == "uav":
            pos, vel = state.uav_pos_enu_m, state.uav_vel_enu_m_s
        else:
            pos, vel = state.load_pos_enu_m, state.load_vel_enu_m_s
        c = o.error_clip_m
        e = tuple(_clip(pos[i] - ref.pos_enu_m[i], c) for i in range(3))
        inside = tuple(abs(pos[i] - ref.pos_enu_m[i]) < c for i in range(3))
        de = tuple(vel[i] - ref.vel_enu_m_s[i] for i in range(3))
        dt = 0.0 if self._t_last is None else max(0.0, state.t_s - self._t_last)
        self._t_last = state.t_s
        if dt > 0.0:  # explicit Euler at the control rate, then clamp (anti-windup)
            lim_s = o.max_thrust_frac
            est.sigma = _clip(est.sigma - dt * ki[2] * e[2] / g, lim_s)
            lim_f = o.max_horizontal_m_s2 * m
            est.force_xy_n = (_clip(est.force_xy_n[0] - dt * ki[0] * m * e[0], lim_f),
                              _clip(est.force_xy_n[1] - dt * ki[1] * m * e[1], lim_f))
        off = (est.force_xy_n[0] / m, est.force_xy_n[1] / m, 0.0)
        d_off = (-ki[0] * e[0], -ki[1] * e[1], 0.0)
        dd_off = (-ki[0] * de[0] if inside[0] else 0.0, -ki[1] * de[1] if inside[1] else 0.0, 0.0)
        a, j, s = ref.acc_enu_m_s2, ref.jerk_enu_m_s3, ref.snap_enu_m_s4
        ref2 = Reference(
            ref.t_s, ref.pos_enu_m, ref.vel_enu_m_s,
            (a[0] + off[0], a[1] + off[1], a[2] + off[2]),
            (j[0] + d_off[0], j[1] + d_off[1], j[2] + d_off[2]),
            (s[0] + dd_off[0], s[1] + dd_off[1], s[2] + dd_off[2]),
            ref.yaw_rad, ref.yaw_rate_rad_s, ref.target,
        )
        cmd = self.inner.update(state, ref2)
        debug = dict(cmd.debug)
        debug.update({"est_thrust_frac": est.sigma, "est_force_x_n": est.force_xy_n[0],
                      "est_force_y_n": est.force_xy_n[1]})
        # the thrust scale multiplies the whole collective (feedback included): a wrong hover
        # thrust scales every vertical gain too, an additive offset would not undo that
        return Command(cmd.quat_wxyz, cmd.thrust_n * (1.0 + est.sigma), cmd.body_rate_ff_flu_rad_s,
                       cmd.torque_flu_nm, debug)
