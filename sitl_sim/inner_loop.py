"""A PX4-like inner loop: the part of the autopilot the simulator stands in for.

attitude setpoint (quaternion, FLU→ENU) + normalised thrust
  → quaternion-error P controller with PX4's roll/pitch-first yaw weighting (MC_ROLL_P, …, MC_YAW_WEIGHT)
  → body-rate setpoint (+ feed-forward), limited by MC_*RATE_MAX
  → rate PID with feed-forward (MC_ROLLRATE_P/I/D/FF/K, integrator limits MC_RR_INT_LIM, …,
    D on the low-passed derivative of the measured rate, IMU_DGYRO_CUTOFF)
  → normalised torque → mixer (PX4 quad-X allocation, normalised like PX4's, with airmode-off
    desaturation: reduce thrust, then roll/pitch, then yaw) → rotor commands 0..1 → plant.

Everything runs every physics step. The thrust curve is linear (PX4 THR_MDL_FAC = 0):
thrust_n = thrust_norm · max_total_thrust_n; its hover value is MPC_THR_HOVER.
The rate integrators are frozen while the UAV stands on the ground (PX4 freezes them when landed).
Pure: no I/O. Frames: ENU/FLU; PX4's FRD signs do not appear here (the rate loop is symmetric).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

from companion.state import ZERO3, QuatWXYZ, Vec3
from sitl_sim.params import VehicleParams
from sitl_sim.physics import Plant

__all__ = ["InnerLoopGains", "InnerLoopSim", "ThrustCurve", "mix_normalised"]

_SQRT1_2 = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class InnerLoopGains:
    """PX4 multicopter attitude/rate parameters (rates in rad/s here; PX4's *_MAX are deg/s).

    The defaults are PX4's stock multicopter values. On the paper vehicle (J = diag(0.005, 0.007,
    0.006) kg·m², 4.6 N rotors on 0.17 m arms, 25 ms motor lag) they give a PX4-like response:
    10 % → 90 % rise of a 10° roll/pitch step ≈ 0.21–0.23 s without overshoot, a 1 rad/s roll/pitch-rate
    step rises in 0.06–0.07 s with ≈ 5 % overshoot, and they stay stable with the rate gains tripled
    (MC_ROLLRATE_K = 3). docs/physics.md has the table and the command that measures it.
    """

    MC_ROLL_P: float = 6.5
    MC_PITCH_P: float = 6.5
    MC_YAW_P: float = 2.8
    MC_YAW_WEIGHT: float = 0.4
    MC_ROLLRATE_P: float = 0.15
    MC_ROLLRATE_I: float = 0.2
    MC_ROLLRATE_D: float = 0.003
    MC_ROLLRATE_FF: float = 0.0
    MC_ROLLRATE_K: float = 1.0
    MC_PITCHRATE_P: float = 0.15
    MC_PITCHRATE_I: float = 0.2
    MC_PITCHRATE_D: float = 0.003
    MC_PITCHRATE_FF: float = 0.0
    MC_PITCHRATE_K: float = 1.0
    MC_YAWRATE_P: float = 0.2
    MC_YAWRATE_I: float = 0.1
    MC_YAWRATE_D: float = 0.0
    MC_YAWRATE_FF: float = 0.0
    MC_YAWRATE_K: float = 1.0
    MC_RR_INT_LIM: float = 0.3
    MC_PR_INT_LIM: float = 0.3
    MC_YR_INT_LIM: float = 0.3
    MC_ROLLRATE_MAX: float = 220.0  # deg/s, as in PX4
    MC_PITCHRATE_MAX: float = 220.0
    MC_YAWRATE_MAX: float = 200.0
    IMU_DGYRO_CUTOFF: float = 30.0  # Hz, low-pass on the rate derivative used by the D term

    def as_params(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_params(cls, params: dict[str, float]) -> InnerLoopGains:
        """Build from a PX4-style parameter dict; unknown names raise KeyError, missing ones keep defaults."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise KeyError(f"unknown inner-loop parameter(s): {', '.join(unknown)}")
        return cls(**{k: float(v) for k, v in params.items()})


class ThrustCurve:
    """Linear thrust curve (PX4 THR_MDL_FAC = 0): thrust_n = norm · max_total_thrust_n."""

    def __init__(self, params: VehicleParams) -> None:
        self.max_total_thrust_n = params.max_total_thrust_n
        self.hover_thrust_norm = params.hover_thrust_norm  # MPC_THR_HOVER (vehicle alone)
        self._m_v_kg = params.m_v_kg
        self._g_m_s2 = params.g_m_s2

    def norm_to_newton(self, x: float) -> float:
        return min(1.0, max(0.0, float(x))) * self.max_total_thrust_n

    def newton_to_norm(self, f: float) -> float:
        return min(1.0, max(0.0, float(f) / self.max_total_thrust_n))

    def hover_thrust_norm_with_load(self, m_l_kg: float) -> float:
        """Normalised thrust that holds the vehicle plus a hanging load of m_l_kg."""
        return (self._m_v_kg + m_l_kg) * self._g_m_s2 / self.max_total_thrust_n


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _body_z(q: Sequence[float]) -> Vec3:
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _shortest_arc(a: Vec3, b: Vec3) -> QuatWXYZ:
    """Unit quaternion of the shortest rotation taking unit vector a to unit vector b."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    w = 1.0 + dot
    if w < 1e-9:
        # antiparallel: rotate pi about any axis orthogonal to a
        if abs(a[0]) < 0.9:
            cx, cy, cz = 0.0, -a[2], a[1]
        else:
            cx, cy, cz = a[2], 0.0, -a[0]
        w = 0.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def attitude_rate_setpoint(q: QuatWXYZ, qd: QuatWXYZ, gains: InnerLoopGains) -> Vec3:
    """PX4's quaternion attitude law: roll/pitch first (reduced attitude), yaw weighted by MC_YAW_WEIGHT."""
    yaw_w = min(1.0, max(0.0, gains.MC_YAW_WEIGHT))
    kp = (gains.MC_ROLL_P, gains.MC_PITCH_P, gains.MC_YAW_P / yaw_w if yaw_w > 1e-4 else gains.MC_YAW_P)
    ez = _body_z(q)
    ezd = _body_z(qd)
    red = _shortest_arc(ez, ezd)
    if abs(red[1]) > 1.0 - 1e-5 or abs(red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = _qmul(red, q)
    qi = (qd_red[0], -qd_red[1], -qd_red[2], -qd_red[3])
    mix = _qmul(qi, qd)
    if mix[0] < 0.0:
        mix = (-mix[0], -mix[1], -mix[2], -mix[3])
    mw = min(1.0, max(-1.0, mix[0]))
    mz = min(1.0, max(-1.0, mix[3]))
    qd_full = _qmul(qd_red, (math.cos(yaw_w * math.acos(mw)), 0.0, 0.0, math.sin(yaw_w * math.asin(mz))))
    qe = _qmul((q[0], -q[1], -q[2], -q[3]), qd_full)
    sgn = 2.0 if qe[0] >= 0.0 else -2.0
    return (sgn * qe[1] * kp[0], sgn * qe[2] * kp[1], sgn * qe[3] * kp[2])


def mix_normalised(thrust_norm: float, torque_norm: Vec3) -> tuple[float, float, float, float]:
    """PX4-like quad-X allocation of normalised thrust and torque to rotor commands 0..1.

    A unit normalised roll/pitch/yaw torque moves each motor by ±1/√2 (PX4 normalises its
    pseudo-inverse that way). Airmode off: lower (never raise) the thrust to fit, then scale
    roll/pitch, then add yaw scaled to what is left.
    """
    r, p, y = torque_norm
    k = _SQRT1_2
    # rotor signs: roll (-,+,+,-), pitch (-,+,-,+), yaw (-,-,+,+) — see sitl_sim.physics
    rp = (k * (-r - p), k * (r + p), k * (r - p), k * (-r + p))
    yw = (-k * y, -k * y, k * y, k * y)
    c = min(1.0, max(0.0, float(thrust_norm)))
    hi = max(rp)
    lo = min(rp)
    if c + hi > 1.0:
        c = max(0.0, 1.0 - hi)
    alpha = 1.0
    if c + lo < 0.0 and lo < 0.0:
        alpha = min(alpha, c / -lo)
    if c + alpha * hi > 1.0 and hi > 0.0:
        alpha = min(alpha, (1.0 - c) / hi)
    u = [c + alpha * v for v in rp]
    beta = 1.0
    for ui, yi in zip(u, yw):
        if ui + beta * yi > 1.0 and yi > 0.0:
            beta = min(beta, (1.0 - ui) / yi)
        elif ui + beta * yi < 0.0 and yi < 0.0:
            beta = min(beta, ui / -yi)
    beta = max(0.0, beta)
    return tuple(min(1.0, max(0.0, ui + beta * yi)) for ui, yi in zip(u, yw))  # type: ignore[return-value]


class InnerLoopSim:
    """Plant + PX4-like attitude P → rate PID(+FF) → mixer, all run every physics step."""

    def __init__(self, plant: Plant, gains: InnerLoopGains | None = None) -> None:
        self._plant = plant
        self.gains = gains or InnerLoopGains()
        self.thrust_curve = ThrustCurve(plant.params)
        self.reset()

    @property
    def plant(self) -> Plant:
        return self._plant

    def reset(self) -> None:
        self._int = [0.0, 0.0, 0.0]
        self._prev_omega: list[float] | None = None
        self._acc = [0.0, 0.0, 0.0]
        self.last_rate_sp_flu_rad_s: Vec3 = ZERO3
        self.last_torque_norm: Vec3 = ZERO3
        self.last_rotor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def _n_steps(self, duration_s: float) -> int:
        n = round(duration_s / self._plant.dt_s)
        if n < 0 or not math.isfinite(duration_s):
            raise ValueError(f"duration_s must be >= 0, got {duration_s!r}")
        return n

    def step_attitude(self, quat_wxyz: Sequence[float], thrust_norm: float, duration_s: float,
                      body_rate_ff_flu_rad_s: Sequence[float] = ZERO3) -> None:
        """Hold an attitude setpoint (FLU→ENU) and normalised thrust for duration_s (rounded to steps)."""
        qd = tuple(float(v) for v in quat_wxyz)
        n = math.sqrt(sum(v * v for v in qd))
        if len(qd) != 4 or not n > 0.0:
            raise ValueError("quat_wxyz must be a non-zero 4-vector")
        qd = (qd[0] / n, qd[1] / n, qd[2] / n, qd[3] / n)
        ff = tuple(float(v) for v in body_rate_ff_flu_rad_s)
        g = self.gains
        for _ in range(self._n_steps(duration_s)):
            x = self._plant._x
            sp = attitude_rate_setpoint((x[6], x[7], x[8], x[9]), qd, g)  # type: ignore[arg-type]
            self._rate_step((sp[0] + ff[0], sp[1] + ff[1], sp[2] + ff[2]), thrust_norm)

    def step_rates(self, omega_flu_rad_s: Sequence[float], thrust_norm: float, duration_s: float) -> None:
        """Hold a body-rate setpoint (FLU, rad/s) and normalised thrust for duration_s."""
        sp = tuple(float(v) for v in omega_flu_rad_s)
        for _ in range(self._n_steps(duration_s)):
            self._rate_step(sp, thrust_norm)  # type: ignore[arg-type]

    def _rate_step(self, rate_sp: Vec3, thrust_norm: float) -> None:
        g = self.gains
        plant = self._plant
        dt = plant.dt_s
        lim = (math.radians(g.MC_ROLLRATE_MAX), math.radians(g.MC_PITCHRATE_MAX),
               math.radians(g.MC_YAWRATE_MAX))
        sp = [min(lim[i], max(-lim[i], rate_sp[i])) for i in range(3)]
        x = plant._x
        om = (x[10], x[11], x[12])
        if self._prev_omega is None:
            self._prev_omega = list(om)
        a = dt / (dt + 1.0 / (2.0 * math.pi * g.IMU_DGYRO_CUTOFF))
        for i in range(3):
            raw = (om[i] - self._prev_omega[i]) / dt
            self._acc[i] += a * (raw - self._acc[i])
        self._prev_omega = list(om)
        kr, kq, ky = g.MC_ROLLRATE_K, g.MC_PITCHRATE_K, g.MC_YAWRATE_K
        kp = (g.MC_ROLLRATE_P * kr, g.MC_PITCHRATE_P * kq, g.MC_YAWRATE_P * ky)
        ki = (g.MC_ROLLRATE_I * kr, g.MC_PITCHRATE_I * kq, g.MC_YAWRATE_I * ky)
        kd = (g.MC_ROLLRATE_D * kr, g.MC_PITCHRATE_D * kq, g.MC_YAWRATE_D * ky)
        kff = (g.MC_ROLLRATE_FF, g.MC_PITCHRATE_FF, g.MC_YAWRATE_FF)
        ilim = (g.MC_RR_INT_LIM, g.MC_PR_INT_LIM, g.MC_YR_INT_LIM)
        torque = []
        for i in range(3):
            err = sp[i] - om[i]
            torque.append(kp[i] * err + self._int[i] - kd[i] * self._acc[i] + kff[i] * sp[i])
        if not plant._ug:
            i400 = math.radians(400.0)
            for i in range(3):
                err = sp[i] - om[i]
                fac = max(0.0, 1.0 - (err / i400) ** 2)
                self._int[i] = min(ilim[i], max(-ilim[i], self._int[i] + fac * ki[i] * err * dt))
        tq = (torque[0], torque[1], torque[2])
        cmd = mix_normalised(thrust_norm, tq)
        self.last_rate_sp_flu_rad_s = (sp[0], sp[1], sp[2])
        self.last_torque_norm = tq
        self.last_rotor_cmd = cmd
        plant.step_rotors(cmd, 1)
