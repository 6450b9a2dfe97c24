"""The plant: a rigid-body quadrotor, a massless inextensible unilateral cable, a point-mass load
and the ground, written from Newton's laws with a constraint force (independent of
companion.model — see docs/physics.md for the equations and their derivation).

Convention: inertial ENU (z up, gravity −g e3), body FLU, quaternions Hamilton w-first rotating
body vectors into ENU, SI units. The ground is the plane z = 0.

Integration: fixed step (default 1 ms) classic RK4 with the discrete modes (cable slack/taut,
load on/off the ground and sticking/slipping, UAV on/off the ground) held constant within a
substep. Events that change velocity (slack → taut jerk, load or UAV touching down, a slipping load
stopping) are located inside the step by regula falsi on the RK4 map and handled exactly there;
transitions without a velocity jump (taut → slack when the tension would go negative, load lift-off
when its normal force would go negative, take-off) are applied at the step boundary where their
condition first holds. After every step the cable constraint is projected (positions and
velocities, keeping the centre of mass and the linear momentum), so drift stays at round-off.

Pure: no I/O, no printing. The hot loop uses plain Python floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.state import IDENTITY_Q, ZERO3, CargoState, QuatWXYZ, Vec3
from sitl_sim.disturbance import ZERO_SAMPLE, Disturbance, DisturbanceSample
from sitl_sim.params import VehicleParams

__all__ = ["ROTOR_SPIN", "Plant", "PlantState", "rotor_positions_flu_m", "wrench_to_rotor_thrusts"]

# PX4 "Quadrotor X" numbering: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
# (sign of x, sign of y) of each rotor in FLU, and its drag-torque sign about body z (FLU):
# a CCW-spinning rotor (seen from above) pushes the body clockwise, i.e. about −z.
_ROTOR_XY_SIGN = ((1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (-1.0, -1.0))
ROTOR_SPIN = (-1.0, -1.0, 1.0, 1.0)  # drag torque about +z_FLU per newton, in units of k_m/k_f

# state vector layout
_N = 23
_P, _V, _Q, _W, _PL, _VL, _T = 0, 3, 6, 10, 13, 16, 19

_GROUND_TOL_M = 1e-9
_MAX_EVENTS_PER_STEP = 8


def rotor_positions_flu_m(params: VehicleParams) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    s = params.arm_length_m / math.sqrt(2.0)
    return tuple((sx * s, sy * s, 0.0) for sx, sy in _ROTOR_XY_SIGN)  # type: ignore[return-value]


def wrench_to_rotor_thrusts(params: VehicleParams, thrust_n: float, torque_flu_nm: Sequence[float]
                            ) -> tuple[float, float, float, float]:
    """Rotor thrusts that produce a collective thrust and body torque (no saturation)."""
    s = params.arm_length_m / math.sqrt(2.0)
    c = params.torque_to_thrust_m
    tx, ty, tz = torque_flu_nm
    # roll = s(-T1+T2+T3-T4), pitch = s(-T1+T2-T3+T4), yaw = c(-T1-T2+T3+T4): orthogonal rows
    a, b, d = tx / s, ty / s, tz / c
    return ((thrust_n - a - b - d) / 4.0, (thrust_n + a + b - d) / 4.0,
            (thrust_n + a - b + d) / 4.0, (thrust_n - a + b + d) / 4.0)


@dataclass(frozen=True, slots=True)
class PlantState:
    t_s: float
    uav_pos_enu_m: Vec3
    uav_vel_enu_m_s: Vec3
    uav_quat_wxyz: QuatWXYZ
    uav_omega_flu_rad_s: Vec3
    load_pos_enu_m: Vec3
    load_vel_enu_m_s: Vec3
    cable_taut: bool
    cable_tension_n: float
    load_on_ground: bool
    uav_on_ground: bool
    rotor_thrust_n: tuple[float, float, float, float]
    # extras (appended, with defaults)
    cable_cut: bool = False
    load_normal_force_n: float = 0.0
    uav_acc_enu_m_s2: Vec3 = ZERO3
    load_acc_enu_m_s2: Vec3 = ZERO3

    def as_cargo_state(self) -> CargoState:
        return CargoState(self.t_s, self.uav_pos_enu_m, self.uav_vel_enu_m_s, self.uav_quat_wxyz,
                          self.uav_omega_flu_rad_s, self.load_pos_enu_m, self.load_vel_enu_m_s)


def _deriv(x: list[float], P: tuple, M: tuple, U: tuple) -> tuple[list[float], float, float]:
    """Time derivative of the state for fixed modes M and held inputs U.

    Returns (dx, tension_n, load_normal_n). P = (m_v, m_l, l, Jx, Jy, Jz, g, s, c, tau, cv, cl, mu).
    M = (taut, load_ground, load_stick, uav_ground, slip_dx, slip_dy).
    U = (wrench_mode, Tc1..Tc4, f, tx, ty, tz, Fdx, Fdy, Fdz, tdx, tdy, tdz, Flx, Fly, Flz).
    """
    (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, lx, ly, lz, ux, uy, uz, T1, T2, T3, T4) = x
    m_v, m_l, ln, Jx, Jy, Jz, g, s, c, tau, cv, cl, mu = P
    taut, lg, ls, ug, sdx, sdy = M
    (wr, c1, c2, c3, c4, fw, twx, twy, twz, fdx, fdy, fdz, tdx, tdy, tdz, flx, fly, flz) = U

    if wr:
        f, tx, ty, tz = fw, twx, twy, twz
        d1 = d2 = d3 = d4 = 0.0
    else:
        f = T1 + T2 + T3 + T4
        tx = s * (-T1 + T2 + T3 - T4)
        ty = s * (-T1 + T2 - T3 + T4)
        tz = c * (-T1 - T2 + T3 + T4)
        d1 = (c1 - T1) / tau
        d2 = (c2 - T2) / tau
        d3 = (c3 - T3) / tau
        d4 = (c4 - T4) / tau

    # body z axis in ENU
    bx = 2.0 * (qx * qz + qw * qy)
    by = 2.0 * (qy * qz - qw * qx)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    # non-cable, non-contact forces
    gvx = f * bx + fdx - cv * vx
    gvy = f * by + fdy - cv * vy
    gvz = f * bz + fdz - cv * vz - m_v * g
    glx = flx - cl * ux
    gly = fly - cl * uy
    glz = flz - cl * uz - m_l * g

    t = 0.0
    nrm = 0.0
    avx = avy = avz = 0.0
    alx = aly = alz = 0.0
    if taut:
        nx = (px - lx) / ln
        ny = (py - ly) / ln
        nz = (pz - lz) / ln
        rvx = vx - ux
        rvy = vy - uy
        rvz = vz - uz
        cen = (rvx * rvx + rvy * rvy + rvz * rvz) / ln
        if ug:
            # UAV held by the ground: load swings about it. a_l·n = |Δv|²/l
            t = m_l * cen - (glx * nx + gly * ny + glz * nz)
            alx = (glx + t * nx) / m_l
            aly = (gly + t * ny) / m_l
            alz = (glz + t * nz) / m_l
        elif lg:
            gvn = gvx * nx + gvy * ny + gvz * nz
            if ls:
                t = gvn + m_v * cen
                nrm = -(glz + t * nz)
            else:
                # slipping: N = -(glz + t nz); a_lxy = (g_lxy + t n_xy - mu N d)/m_l = A0 + t A1
                a0x = (glx + mu * glz * sdx) / m_l
                a0y = (gly + mu * glz * sdy) / m_l
                a1x = (nx + mu * nz * sdx) / m_l
                a1y = (ny + mu * nz * sdy) / m_l
                t = (gvn / m_v - (a0x * nx + a0y * ny) + cen) / (1.0 / m_v + a1x * nx + a1y * ny)
                nrm = -(glz + t * nz)
                alx = a0x + t * a1x
                aly = a0y + t * a1y
            avx = (gvx - t * nx) / m_v
            avy = (gvy - t * ny) / m_v
            avz = (gvz - t * nz) / m_v
        else:
            red = m_v * m_l / (m_v + m_l)
            t = red * ((gvx / m_v - glx / m_l) * nx + (gvy / m_v - gly / m_l) * ny
                       + (gvz / m_v - glz / m_l) * nz + cen)
            avx = (gvx - t * nx) / m_v
            avy = (gvy - t * ny) / m_v
            avz = (gvz - t * nz) / m_v
            alx = (glx + t * nx) / m_l
            aly = (gly + t * ny) / m_l
            alz = (glz + t * nz) / m_l
    else:
        if not ug:
            avx = gvx / m_v
            avy = gvy / m_v
            avz = gvz / m_v
        if lg:
            nrm = -glz
            if not ls:
                alx = (glx - mu * nrm * sdx) / m_l
                aly = (gly - mu * nrm * sdy) / m_l
        else:
            alx = glx / m_l
            aly = gly / m_l
            alz = glz / m_l

    if ug:
        dqw = dqx = dqy = dqz = 0.0
        dwx = dwy = dwz = 0.0
        avx = avy = avz = 0.0
    else:
        dqw = -0.5 * (qx * wx + qy * wy + qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy + qz * wx - qx * wz)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        hx = Jx * wx
        hy = Jy * wy
        hz = Jz * wz
        dwx = (tx + tdx - (wy * hz - wz * hy)) / Jx
        dwy = (ty + tdy - (wz * hx - wx * hz)) / Jy
        dwz = (tz + tdz - (wx * hy - wy * hx)) / Jz

    return ([vx, vy, vz, avx, avy, avz, dqw, dqx, dqy, dqz, dwx, dwy, dwz,
             ux, uy, uz, alx, aly, alz, d1, d2, d3, d4], t, nrm)


def _rk4(x: list[float], h: float, P: tuple, M: tuple, U: tuple) -> list[float]:
    k1 = _deriv(x, P, M, U)[0]
    h2 = 0.5 * h
    k2 = _deriv([a + h2 * b for a, b in zip(x, k1)], P, M, U)[0]
    k3 = _deriv([a + h2 * b for a, b in zip(x, k2)], P, M, U)[0]
    k4 = _deriv([a + h * b for a, b in zip(x, k3)], P, M, U)[0]
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


class Plant:
    """UAV + cable + load + ground. Drive it with `step_rotors` or `step_wrench`; read `state`."""

    def __init__(self, params: VehicleParams, dt_s: float = 0.001, rng: np.random.Generator | None = None,
                 disturbance: Disturbance | None = None) -> None:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive number, got {dt_s!r}")
        self.params = params
        self.dt_s = float(dt_s)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.disturbance = disturbance
        p = params
        self._P = (p.m_v_kg, p.m_l_kg, p.cable_length_m, *p.inertia_diag_kg_m2, p.g_m_s2,
                   p.arm_length_m / math.sqrt(2.0), p.torque_to_thrust_m, p.motor_time_constant_s,
                   p.uav_drag_coeff_n_s_m, p.load_drag_coeff_n_s_m, p.ground_friction_coeff)
        self._eta = [1.0, 1.0, 1.0, 1.0]
        self._cut = False
        self.max_constraint_drift_m = 0.0  # largest | |T_v − T_l| − l | seen before projection
        self.event_log: list[tuple[float, str]] = []
        self._last_sample: DisturbanceSample = ZERO_SAMPLE
        self.set_state(uav_pos_enu_m=(0.0, 0.0, p.cable_length_m), load_pos_enu_m=(0.0, 0.0, 0.0))

    # ------------------------------------------------------------------ state
    def set_state(self, *, uav_pos_enu_m: Sequence[float], load_pos_enu_m: Sequence[float],
                  uav_quat_wxyz: Sequence[float] = IDENTITY_Q, uav_vel_enu_m_s: Sequence[float] = ZERO3,
                  uav_omega_flu_rad_s: Sequence[float] = ZERO3, load_vel_enu_m_s: Sequence[float] = ZERO3,
                  t_s: float = 0.0, rotor_thrust_n: Sequence[float] | None = None) -> None:
        """Set the full state and infer the discrete flags (contact, taut) from it.

        A body at z <= 1e-9 m is on the ground (a UAV there is held: its velocity and rates are
        zeroed). The cable is taut when the distance equals l (within 1e-9·l) and the tension the
        current inputs would need is positive; a separating relative velocity at full length is
        removed by the inelastic jerk. Raises ValueError for a body below ground or a distance
        beyond the cable length.
        """
        vals = [*map(float, uav_pos_enu_m), *map(float, uav_vel_enu_m_s), *map(float, uav_quat_wxyz),
                *map(float, uav_omega_flu_rad_s), *map(float, load_pos_enu_m), *map(float, load_vel_enu_m_s)]
        if len(vals) != 19:
            raise ValueError("set_state: vectors must have 3 components and the quaternion 4")
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("set_state: all values must be finite")
        qn = math.sqrt(sum(v * v for v in vals[_Q:_Q + 4]))
        if qn < 1e-9:
            raise ValueError("set_state: quaternion has zero norm")
        for i in range(_Q, _Q + 4):
            vals[i] /= qn
        ln = self.params.cable_length_m
        if vals[_P + 2] < -_GROUND_TOL_M or vals[_PL + 2] < -_GROUND_TOL_M:
            raise ValueError("set_state: a body is below the ground (z < 0)")
        d = math.dist(vals[_P:_P + 3], vals[_PL:_PL + 3])
        if d > ln * (1.0 + 1e-9):
            raise ValueError(f"set_state: UAV-load distance {d:.6g} m exceeds the cable length {ln:g} m")
        if rotor_thrust_n is None:
            rotors = [0.0, 0.0, 0.0, 0.0]
        else:
            rotors = [float(v) for v in rotor_thrust_n]
            if len(rotors) != 4:
                raise ValueError("set_state: rotor_thrust_n needs 4 values")
        self._x = vals + rotors
        self._t = float(t_s)
        self._taut = d >= ln * (1.0 - 1e-9) and not self._cut
        self._lg = vals[_PL + 2] <= _GROUND_TOL_M and vals[_VL + 2] <= 0.0
        self._ug = vals[_P + 2] <= _GROUND_TOL_M and vals[_V + 2] <= 0.0
        self._ls = True
        self._sd = (0.0, 0.0)
        x = self._x
        if self._ug:
            x[_P + 2] = 0.0
            for i in range(_V, _V + 3):
                x[i] = 0.0
            for i in range(_W, _W + 3):
                x[i] = 0.0
        if self._lg:
            x[_PL + 2] = 0.0
            x[_VL + 2] = 0.0
            self._set_slip_from_velocity()
        if self._taut:
            rel_n = self._rel_normal_speed()
            if rel_n > 0.0:
                self._cable_jerk()
            self._project()
        self._U = self._inputs_rotor((0.0, 0.0, 0.0, 0.0))
        self._settle_modes()

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def state(self) -> PlantState:
        x = self._x
        dx, t, nrm = _deriv(x, self._P, self._modes(), self._U)
        return PlantState(
            t_s=self._t,
            uav_pos_enu_m=(x[0], x[1], x[2]),
            uav_vel_enu_m_s=(x[3], x[4], x[5]),
            uav_quat_wxyz=(x[6], x[7], x[8], x[9]),
            uav_omega_flu_rad_s=(x[10], x[11], x[12]),
            load_pos_enu_m=(x[13], x[14], x[15]),
            load_vel_enu_m_s=(x[16], x[17], x[18]),
            cable_taut=self._taut,
            cable_tension_n=t if self._taut else 0.0,
            load_on_ground=self._lg,
            uav_on_ground=self._ug,
            rotor_thrust_n=(x[19], x[20], x[21], x[22]),
            cable_cut=self._cut,
            load_normal_force_n=nrm if self._lg else 0.0,
            uav_acc_enu_m_s2=(dx[3], dx[4], dx[5]),
            load_acc_enu_m_s2=(dx[16], dx[17], dx[18]),
        )

    # ------------------------------------------------------------------ faults and disturbances
    def set_disturbance(self, disturbance: Disturbance | None) -> None:
        self.disturbance = disturbance

    def cut_cable(self) -> None:
        """The cable snaps: from now on the bodies are independent."""
        self._cut = True
        self._taut = False
        self.event_log.append((self._t, "cable_cut"))

    def set_motor_efficiency(self, index: int, eta: float) -> None:
        """Scale motor `index` (0..3, PX4 order) steady-state thrust by `eta` in [0, 1]."""
        if not 0 <= index < 4:
            raise ValueError(f"motor index must be 0..3, got {index}")
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"motor efficiency must be in [0, 1], got {eta}")
        self._eta[index] = float(eta)

    # ------------------------------------------------------------------ stepping
    def step_rotors(self, rotor_cmd: Sequence[float], n_steps: int = 1) -> None:
        """Advance n_steps physics steps with normalised rotor commands (clamped to 0..1) held."""
        tmax = self.params.max_thrust_per_rotor_n
        eta = self._eta
        cmds = [min(1.0, max(0.0, float(u))) * tmax * e for u, e in zip(rotor_cmd, eta)]
        if len(cmds) != 4:
            raise ValueError("step_rotors needs 4 rotor commands")
        for _ in range(n_steps):
            self._U = self._inputs_rotor(cmds)
            self._step()

    def step_wrench(self, thrust_n: float, torque_flu_nm: Sequence[float] = ZERO3, n_steps: int = 1) -> None:
        """Advance with an ideal collective thrust (along body z, N) and body torque (FLU, N·m),
        bypassing motors and mixer (the paper's torque-level input). Rotor states are set to the
        thrusts that would produce this wrench (unsaturated), for reporting only."""
        tx, ty, tz = (float(v) for v in torque_flu_nm)
        f = float(thrust_n)
        rot = wrench_to_rotor_thrusts(self.params, f, (tx, ty, tz))
        for _ in range(n_steps):
            self._x[_T:_T + 4] = list(rot)
            self._U = self._inputs_wrench(f, tx, ty, tz)
            self._step()

    def wrench_accelerations(self, thrust_n: float, torque_flu_nm: Sequence[float] = ZERO3
                             ) -> tuple[Vec3, Vec3, Vec3, float, bool]:
        """Accelerations the current state would have under an ideal wrench input, without stepping:
        (uav_acc_enu_m_s2, load_acc_enu_m_s2, omega_dot_flu_rad_s2, cable_tension_n, cable_taut).
        The disturbance last sampled is included. The plant's state and modes are left unchanged."""
        saved = (self._taut, self._lg, self._ls, self._ug, self._sd, self._U, list(self.event_log))
        try:
            tx, ty, tz = (float(v) for v in torque_flu_nm)
            self._U = self._inputs_wrench(float(thrust_n), tx, ty, tz)
            self._settle_modes()
            dx, t, _ = _deriv(self._x, self._P, self._modes(), self._U)
            taut = self._taut
        finally:
            self._taut, self._lg, self._ls, self._ug, self._sd, self._U, self.event_log = saved
        return ((dx[3], dx[4], dx[5]), (dx[16], dx[17], dx[18]), (dx[10], dx[11], dx[12]),
                t if taut else 0.0, taut)

    # ------------------------------------------------------------------ internals
    def _modes(self) -> tuple:
        return (self._taut, self._lg, self._ls, self._ug, self._sd[0], self._sd[1])

    def _dist_sample(self) -> DisturbanceSample:
        if self.disturbance is None:
            return ZERO_SAMPLE
        return self.disturbance.sample(self._t, self.dt_s, self.rng)

    def _inputs_rotor(self, cmds: Sequence[float]) -> tuple:
        d = self._last_sample
        return (False, cmds[0], cmds[1], cmds[2], cmds[3], 0.0, 0.0, 0.0, 0.0,
                *d.force_enu_n, *d.torque_flu_nm, *d.load_force_enu_n)

    def _inputs_wrench(self, f: float, tx: float, ty: float, tz: float) -> tuple:
        d = self._last_sample
        return (True, 0.0, 0.0, 0.0, 0.0, f, tx, ty, tz,
                *d.force_enu_n, *d.torque_flu_nm, *d.load_force_enu_n)

    def _step(self) -> None:
        self._last_sample = self._dist_sample()
        U = self._U
        self._U = (*U[:9], *self._last_sample.force_enu_n, *self._last_sample.torque_flu_nm,
                   *self._last_sample.load_force_enu_n)
        self._settle_modes()
        remaining = self.dt_s
        events = 0
        while remaining > 0.0:
            x0 = self._x
            M = self._modes()
            x1 = _rk4(x0, remaining, self._P, M, self._U)
            ev = self._violations(x1)
            if ev is None or events >= _MAX_EVENTS_PER_STEP:
                self._x = x1
                self._t += remaining
                break
            frac, x_ev, kind = self._locate(x0, remaining, M, ev)
            self._x = x_ev
            self._t += frac * remaining
            remaining -= frac * remaining
            self._handle_event(kind)
            self._settle_modes()
            events += 1
            if remaining <= 1e-15:
                break
        self._after_step()

    def _event_fns(self, x: list[float]) -> list[tuple[str, float]]:
        """Event functions; a positive value is a violation (the event happened)."""
        out = []
        ln = self.params.cable_length_m
        if not self._taut and not self._cut:
            d2 = (x[0] - x[13]) ** 2 + (x[1] - x[14]) ** 2 + (x[2] - x[15]) ** 2
            out.append(("taut", (d2 - ln * ln) / (2.0 * ln)))
        if not self._lg:
            out.append(("load_touchdown", -x[15]))
        if not self._ug:
            out.append(("uav_touchdown", -x[2]))
        if self._lg and not self._ls:
            out.append(("load_stop", -(x[16] * self._sd[0] + x[17] * self._sd[1])))
        return out

    def _violations(self, x1: list[float]) -> list[str] | None:
        tol = {"taut": 1e-12, "load_touchdown": _GROUND_TOL_M * 0.1, "uav_touchdown": _GROUND_TOL_M * 0.1,
               "load_stop": 0.0}
        hits = [k for k, v in self._event_fns(x1) if v > tol[k]]
        return hits or None

    def _locate(self, x0: list[float], h: float, M: tuple, kinds: list[str]
                ) -> tuple[float, list[float], str]:
        """Earliest event among `kinds` inside [0, h]: regula falsi (Illinois) on the RK4 map."""
        best = (1.0, None, kinds[0])
        for kind in kinds:
            def g(s: float, kind: str = kind) -> tuple[float, list[float]]:
                xs = _rk4(x0, s * h, self._P, M, self._U) if s > 0.0 else list(x0)
                return dict(self._event_fns(xs))[kind], xs

            lo, hi = 0.0, best[0]
            glo, xlo = g(lo)
            ghi, _ = g(hi)
            if glo >= 0.0:
                best = (0.0, xlo, kind)
                continue
            if ghi <= 0.0:
                continue
            side = 0
            for _ in range(60):
                s = (lo * ghi - hi * glo) / (ghi - glo)
                if not lo < s < hi:
                    s = 0.5 * (lo + hi)
                gs, xs = g(s)
                if gs > 0.0:
                    hi, ghi = s, gs
                    if side == 1:
                        glo *= 0.5
                    side = 1
                else:
                    lo, glo, xlo = s, gs, xs
                    if side == -1:
                        ghi *= 0.5
                    side = -1
                if hi - lo < 1e-12 or -1e-13 < gs <= 0.0:
                    break
            best = (lo, xlo, kind)
        frac, xe, kind = best
        assert xe is not None
        return frac, xe, kind

    def _handle_event(self, kind: str) -> None:
        x = self._x
        self.event_log.append((self._t, kind))
        if kind == "taut":
            self._taut = True
            self._project_positions()
            if self._rel_normal_speed() > 0.0:
                self._cable_jerk()
        elif kind == "load_touchdown":
            self._load_impact()
        elif kind == "uav_touchdown":
            x[_P + 2] = 0.0
            for i in (_V, _V + 1, _V + 2, _W, _W + 1, _W + 2):
                x[i] = 0.0
            self._ug = True
            if self._taut and self._rel_normal_speed() > 0.0:
                self._cable_jerk()
        elif kind == "load_stop":
            x[_VL] = 0.0
            x[_VL + 1] = 0.0
            self._ls = True

    def _rel_normal_speed(self) -> float:
        """(v − v_l)·n with n the unit vector from the load to the UAV; > 0 means separating."""
        x = self._x
        dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        return ((x[3] - x[16]) * dx + (x[4] - x[17]) * dy + (x[5] - x[18]) * dz) / d

    def _unit_n(self) -> tuple[float, float, float]:
        x = self._x
        dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        return dx / d, dy / d, dz / d

    def _cable_jerk(self) -> None:
        """Inelastic slack → taut impulse J ≥ 0 along the cable (UAV −J n, load +J n), plus a
        ground impulse on the load if it rests on the ground and would be pushed into it. A UAV
        held by the ground takes the impulse as an infinite mass."""
        x = self._x
        m_v, m_l = self.params.m_v_kg, self.params.m_l_kg
        inv_v = 0.0 if self._ug else 1.0 / m_v
        inv_l = 1.0 / m_l
        nx, ny, nz = self._unit_n()
        e = self._rel_normal_speed()
        jc = e / (inv_v + inv_l)
        jg = 0.0
        if self._lg and x[_VL + 2] + jc * nz * inv_l < 0.0:
            # solve: vlz + (jg + jc nz)/m_l = 0 ; e − jc(inv_v + inv_l) − jg nz inv_l = 0
            a11, a12, b1 = nz * inv_l, inv_l, -x[_VL + 2]
            a21, a22, b2 = inv_v + inv_l, nz * inv_l, e
            det = a11 * a22 - a12 * a21
            jc = (b1 * a22 - a12 * b2) / det
            jg = (a11 * b2 - a21 * b1) / det
            jc = max(jc, 0.0)
            jg = max(jg, 0.0)
        for i, n in enumerate((nx, ny, nz)):
            x[_V + i] -= jc * n * inv_v
            x[_VL + i] += jc * n * inv_l
        x[_VL + 2] += jg * inv_l
        if self._lg and x[_VL + 2] > 0.0:
            self._lg = False
        if self._lg:
            x[_VL + 2] = 0.0
            self._set_slip_from_velocity()

    def _load_impact(self) -> None:
        """Load hits the ground: inelastic normal impulse (with the taut cable sharing it) and a
        Coulomb friction impulse that reduces the horizontal speed by at most mu·J_g/m_l."""
        x = self._x
        m_v, m_l = self.params.m_v_kg, self.params.m_l_kg
        x[_PL + 2] = 0.0
        vlz = x[_VL + 2]
        jg = -m_l * vlz
        if self._taut:
            inv_v = 0.0 if self._ug else 1.0 / m_v
            inv_l = 1.0 / m_l
            nx, ny, nz = self._unit_n()
            e = self._rel_normal_speed()
            a11, a12, b1 = nz * inv_l, inv_l, -vlz
            a21, a22, b2 = inv_v + inv_l, nz * inv_l, e
            det = a11 * a22 - a12 * a21
            jc = (b1 * a22 - a12 * b2) / det if abs(det) > 1e-15 else -1.0
            if jc > 0.0:
                jg = (a11 * b2 - a21 * b1) / det
                for i, n in enumerate((nx, ny, nz)):
                    x[_V + i] -= jc * n * inv_v
                    x[_VL + i] += jc * n * inv_l
            else:
                self._taut = False
        x[_VL + 2] = 0.0
        jg = max(jg, 0.0)
        hs = math.hypot(x[_VL], x[_VL + 1])
        if hs > 0.0:
            dv = min(hs, self.params.ground_friction_coeff * jg / m_l)
            x[_VL] -= dv * x[_VL] / hs
            x[_VL + 1] -= dv * x[_VL + 1] / hs
        self._lg = True
        self._set_slip_from_velocity()

    def _set_slip_from_velocity(self) -> None:
        x = self._x
        hs = math.hypot(x[_VL], x[_VL + 1])
        if hs > 1e-12:
            self._ls = False
            self._sd = (x[_VL] / hs, x[_VL + 1] / hs)
        else:
            x[_VL] = 0.0
            x[_VL + 1] = 0.0
            self._ls = True
            self._sd = (0.0, 0.0)

    def _settle_modes(self) -> None:
        """Switch the discrete modes whose consistency conditions fail at the current state."""
        mu = self.params.ground_friction_coeff
        for _ in range(8):
            if self._ug and self._lg and self._taut:
                self._taut = False
            _, t, nrm = _deriv(self._x, self._P, self._modes(), self._U)
            if self._taut and t < 0.0:
                self._taut = False
                self.event_log.append((self._t, "slack"))
                continue
            if self._lg and nrm < 0.0:
                self._lg = False
                self._ls = True
                self._sd = (0.0, 0.0)
                self.event_log.append((self._t, "load_liftoff"))
                continue
            if self._lg and self._ls:
                x = self._x
                U = self._U
                fx = U[15] - self.params.load_drag_coeff_n_s_m * x[_VL]
                fy = U[16] - self.params.load_drag_coeff_n_s_m * x[_VL + 1]
                if self._taut:
                    nx, ny, _ = self._unit_n()
                    fx += t * nx
                    fy += t * ny
                ft = math.hypot(fx, fy)
                if ft > mu * nrm and ft > 0.0:
                    self._ls = False
                    self._sd = (fx / ft, fy / ft)
                    self.event_log.append((self._t, "load_slip"))
                    continue
            if self._ug:
                x = self._x
                U = self._U
                if U[0]:
                    f = U[5]
                else:
                    f = x[19] + x[20] + x[21] + x[22]
                bz = 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])
                fz = f * bz + U[11] - self.params.m_v_kg * self.params.g_m_s2
                if self._taut:
                    fz -= t * self._unit_n()[2]
                if fz > 0.0:
                    self._ug = False
                    self.event_log.append((self._t, "uav_takeoff"))
                    continue
            break

    def _project_positions(self) -> None:
        x = self._x
        ln = self.params.cable_length_m
        nx, ny, nz = self._unit_n()
        d = math.dist(x[0:3], x[13:16])
        err = d - ln
        if self._ug:
            wv, wl = 0.0, 1.0
        elif self._lg:
            wv, wl = 1.0, 0.0
        else:
            m = self.params.m_total_kg
            wv, wl = self.params.m_l_kg / m, self.params.m_v_kg / m
        for i, n in enumerate((nx, ny, nz)):
            x[_P + i] -= wv * err * n
            x[_PL + i] += wl * err * n

    def _project(self) -> None:
        """Put the state back on the taut constraint: |T_v − T_l| = l and (v − v_l)·n = 0, moving
        the bodies along the cable in inverse proportion to their masses (centre of mass and
        momentum unchanged); a body held by the ground does not move."""
        self._project_positions()
        x = self._x
        nx, ny, nz = self._unit_n()
        e = self._rel_normal_speed()
        if self._ug:
            wv, wl = 0.0, 1.0
        elif self._lg:
            wv, wl = 1.0, 0.0
        else:
            m = self.params.m_total_kg
            wv, wl = self.params.m_l_kg / m, self.params.m_v_kg / m
        for i, n in enumerate((nx, ny, nz)):
            x[_V + i] -= wv * e * n
            x[_VL + i] += wl * e * n

    def _after_step(self) -> None:
        x = self._x
        qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        for i in range(6, 10):
            x[i] /= qn
        if self._lg:
            x[_PL + 2] = 0.0
            x[_VL + 2] = 0.0
        if self._ug:
            x[_P + 2] = 0.0
        if self._taut:
            drift = abs(math.dist(x[0:3], x[13:16]) - self.params.cable_length_m)
            if drift > self.max_constraint_drift_m:
                self.max_constraint_drift_m = drift
            self._project()
