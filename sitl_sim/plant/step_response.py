"""Step responses of the PX4-like inner loop on the plant (pure; used by tests, docs and the benchmark).

The vehicle starts in hover with the load hanging at rest (rotors at the loaded hover thrust), the
inner loop is commanded the loaded hover thrust and a step of the attitude setpoint (roll, pitch
or yaw) or of the body-rate setpoint, and the response is measured on the plant's true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_sim.plant.inner_loop import InnerLoopGains, InnerLoopSim
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.physics import Plant

__all__ = ["StepResponse", "attitude_step_response", "rate_step_response"]


@dataclass(frozen=True, slots=True)
class StepResponse:
    axis: str
    step: float  # rad (attitude) or rad/s (rate)
    rise_time_s: float  # 10 % → 90 % of the step
    overshoot_frac: float  # (peak − step) / step, ≥ 0
    settling_time_s: float  # last time outside ±5 % of the step
    final_error_frac: float  # |value(end) − step| / step
    cross_axis_peak_rad: float  # largest excursion of the other two axes


def _hover_plant(params: VehicleParams, dt_s: float) -> Plant:
    plant = Plant(params, dt_s)
    per = params.m_total_kg * params.g_m_s2 / 4.0
    z = 5.0
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, z + params.cable_length_m), load_pos_enu_m=(0.0, 0.0, z),
                    rotor_thrust_n=(per,) * 4)
    return plant


def _euler_zyx(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _metrics(axis: str, step: float, t: list[float], y: list[list[float]], idx: int) -> StepResponse:
    v = [row[idx] / step for row in y]
    t10 = next((ti for ti, vi in zip(t, v) if vi >= 0.1), math.inf)
    t90 = next((ti for ti, vi in zip(t, v) if vi >= 0.9), math.inf)
    peak = max(v)
    settle = 0.0
    for ti, vi in zip(t, v):
        if abs(vi - 1.0) > 0.05:
            settle = ti
    cross = max(abs(row[j]) for row in y for j in range(3) if j != idx)
    return StepResponse(axis, step, t90 - t10, max(0.0, peak - 1.0), settle, abs(v[-1] - 1.0), cross)


def _step_response(params: VehicleParams, axis: str, step: float, gains: InnerLoopGains | None,
                   duration_s: float, dt_s: float, rates: bool) -> StepResponse:
    """Hover, then step the attitude (rad) or body-rate (rad/s) setpoint of one axis and measure
    the Euler angles or the body rates."""
    idx = {"roll": 0, "pitch": 1, "yaw": 2}[axis]
    plant = _hover_plant(params, dt_s)
    loop = InnerLoopSim(plant, gains)
    thr = loop.thrust_curve.hover_thrust_norm_with_load(params.m_l_kg)
    sp = [0.0, 0.0, 0.0]
    sp[idx] = step
    if not rates:
        r, p, y = sp
        cr, sr, cp, spp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                                   math.cos(y / 2), math.sin(y / 2))
        qd = (cr * cp * cy + sr * spp * sy, sr * cp * cy - cr * spp * sy, cr * spp * cy + sr * cp * sy,
              cr * cp * sy - sr * spp * cy)
    t: list[float] = []
    out: list[list[float]] = []
    for _ in range(round(duration_s / dt_s)):
        if rates:
            loop.step_rates(sp, thr, dt_s)
        else:
            loop.step_attitude(qd, thr, dt_s)
        s = plant.state
        t.append(s.t_s)
        out.append(list(s.uav_omega_flu_rad_s) if rates else list(_euler_zyx(s.uav_quat_wxyz)))
    return _metrics(axis, step, t, out, idx)


def attitude_step_response(params: VehicleParams, axis: str = "roll", step_rad: float = math.radians(10.0),
                           gains: InnerLoopGains | None = None, duration_s: float = 1.5,
                           dt_s: float = 0.001) -> StepResponse:
    return _step_response(params, axis, step_rad, gains, duration_s, dt_s, rates=False)


def rate_step_response(params: VehicleParams, axis: str = "roll", step_rad_s: float = 1.0,
                       gains: InnerLoopGains | None = None, duration_s: float = 0.5,
                       dt_s: float = 0.001) -> StepResponse:
    return _step_response(params, axis, step_rad_s, gains, duration_s, dt_s, rates=True)
