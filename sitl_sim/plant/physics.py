"""The plant: a rigid-body quadrotor, a massless inextensible unilateral cable, a point-mass load
and the ground, written from Newton's laws with a constraint force (independent of
companion.model.cargo — see docs/physics.md for the equations and their derivation).

Convention: inertial ENU (z up, gravity −g e3), body FLU, quaternions Hamilton w-first rotating
body vectors into ENU, SI units. The ground is the plane z = 0.

Integration: fixed step (default 1 ms) classic RK4 with the discrete modes (cable slack/taut,
load on/off the ground and sticking/slipping, UAV on/off the ground) held constant within a
substep. Events that change velocity (slack → taut jerk, load or UAV touching down, a slipping load
stopping) are located inside the step by regula falsi on the RK4 map and handled exactly there;
transitions without a velocity jump (taut → slack when the tension would go negative, load lift-off
when its normal force would go negative, slip onset, take-off) are applied at the step boundary where their
condition first holds. After every step the cable constraint is projected (positions and
velocities, keeping the centre of mass and the linear momentum), so drift stays at round-off.

Pure: no I/O, no printing. The per-step numerics (derivative, RK4, consistency and event checks,
projection) are the kernels of `sitl_sim.plant._kernels`, compiled with numba when available; a step in
which a mode changes or an event happens falls back to the Python logic here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar, cast

import numpy as np

from sitl_sim.plant import _kernels as K
from sitl_sim.plant.disturbance import Disturbance, DisturbanceSample, ReadAheadDisturbance
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.types import IDENTITY_Q, ZERO3, QuatWXYZ, Vec3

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
_D_CHUNK = 1024
_NO_D = np.zeros((1, 9))


def rotor_positions_flu_m(params: VehicleParams) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    s = params.arm_length_m / math.sqrt(2.0)
    (ax, ay), (bx, by), (cx, cy), (dx, dy) = _ROTOR_XY_SIGN
    return ((ax * s, ay * s, 0.0), (bx * s, by * s, 0.0), (cx * s, cy * s, 0.0), (dx * s, dy * s, 0.0))


def wrench_to_rotor_thrusts(params: VehicleParams, thrust_n: float, torque_flu_nm: Sequence[float]
                            ) -> tuple[float, float, float, float]:
    """Rotor thrusts that produce a collective thrust and body torque (no saturation)."""
    tx, ty, tz = torque_flu_nm
    s = params.arm_length_m / math.sqrt(2.0)
    out = K.split_wrench(s, params.torque_to_thrust_m, float(thrust_n), float(tx), float(ty), float(tz))
    return out  # type: ignore[no-any-return]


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


# A stepping kernel: (x, dt_s, P, M, U, eta, n_max, disturbance rows, use_rows) -> (steps done,
# status, constraint drift); it stops early (status != 0) at the first step needing the event logic.
StepKernel = Callable[
    [np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, np.ndarray, bool],
    tuple[int, int, float],
]


_event_kernels_loaded = False  # Plant._load_event_kernels ran in this process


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
        # (the disturbance, whether it can be read ahead): a runtime Protocol check costs ~30 µs
        self._read_ahead: tuple[object, bool] = (None, False)
        self._wrench_params: VehicleParams | None = None
        self._wrench_sc = (1.0, 1.0)
        p = params
        self._P = np.array([p.m_v_kg, p.m_l_kg, p.cable_length_m, *p.inertia_diag_kg_m2, p.g_m_s2,
                            p.arm_length_m / math.sqrt(2.0), p.torque_to_thrust_m, p.motor_time_constant_s,
                            p.uav_drag_coeff_n_s_m, p.load_drag_coeff_n_s_m, p.ground_friction_coeff])
        self._M = np.zeros(7)
        self._U = np.zeros(18)
        # U[9:18] (the disturbance inputs) may hold a disturbance's values: zeroed before the next
        # undisturbed step only then (the fill is half a microsecond, every control period)
        self._u_disturbed = False
        self._x = np.zeros(_N)
        self._dx = np.zeros(_N)
        self._eta = np.ones(4)
        self._eta_list = [1.0, 1.0, 1.0, 1.0]
        self.max_constraint_drift_m = 0.0  # largest | |T_v − T_l| − l | seen before projection
        self.event_log: list[tuple[float, str]] = []
        self.set_state(uav_pos_enu_m=(0.0, 0.0, p.cable_length_m), load_pos_enu_m=(0.0, 0.0, 0.0))
        self._load_event_kernels()

    def _load_event_kernels(self) -> None:
        """Load (or compile, the first time on a machine) the kernels a plant calls only at a mode
        event (the cable going taut or slack, a touchdown), once per process, on copies of this
        plant's arrays: otherwise the first event of a flight waits for numba (0.3 s from its
        cache, seconds when cold), found with a hook on numba's dispatcher during `companion fly`
        on the bundled simulator (tests/test_fly_e2e.py)."""
        global _event_kernels_loaded
        if _event_kernels_loaded:
            return
        x = self._x.copy()
        K.rk4(x, self.dt_s, self._P, self._M, self._U)
        K.after_step(x.copy(), self._P, self._M)
        K.project_taut(x.copy(), self._P, self._M)
        t, nrm = K.deriv(x, self._P, self._M, self._U, np.zeros(_N))
        K.mode_violation(x, self._P, self._M, self._U, t, nrm)
        _event_kernels_loaded = True

    # ------------------------------------------------------------------ discrete modes (in self._M)
    @property
    def _taut(self) -> bool:
        return bool(self._M[0] > 0.5)

    @_taut.setter
    def _taut(self, v: bool) -> None:
        self._M[0] = 1.0 if v else 0.0

    @property
    def _lg(self) -> bool:
        return bool(self._M[1] > 0.5)

    @_lg.setter
    def _lg(self, v: bool) -> None:
        self._M[1] = 1.0 if v else 0.0

    @property
    def _ls(self) -> bool:
        return bool(self._M[2] > 0.5)

    @_ls.setter
    def _ls(self, v: bool) -> None:
        self._M[2] = 1.0 if v else 0.0

    @property
    def _ug(self) -> bool:
        return bool(self._M[3] > 0.5)

    @_ug.setter
    def _ug(self, v: bool) -> None:
        self._M[3] = 1.0 if v else 0.0

    @property
    def _sd(self) -> tuple[float, float]:
        return float(self._M[4]), float(self._M[5])

    @_sd.setter
    def _sd(self, v: tuple[float, float]) -> None:
        self._M[4], self._M[5] = v

    @property
    def _cut(self) -> bool:
        return bool(self._M[6] > 0.5)

    @_cut.setter
    def _cut(self, v: bool) -> None:
        self._M[6] = 1.0 if v else 0.0

    # ------------------------------------------------------------------ state
    def set_state(self, *, uav_pos_enu_m: Sequence[float], load_pos_enu_m: Sequence[float],
                  uav_quat_wxyz: Sequence[float] = IDENTITY_Q, uav_vel_enu_m_s: Sequence[float] = ZERO3,
                  uav_omega_flu_rad_s: Sequence[float] = ZERO3, load_vel_enu_m_s: Sequence[float] = ZERO3,
                  t_s: float = 0.0, rotor_thrust_n: Sequence[float] | None = None) -> None:
        """Set the full state and infer the discrete flags (contact, taut) from it.

        A body at z <= 1e-9 m is on the ground (a UAV there is held: its velocity and rates are
        zeroed). The cable is taut when the distance equals l (within 1e-9·l) and the tension the
        current inputs would need is positive; a separating relative velocity at full length is
        removed by the inelastic jerk, an approaching one leaves the cable slack. Rotor thrusts
        default to zero. The held inputs are reset (zero rotor commands, no wrench); the cable-cut
        flag and motor efficiencies are kept; `event_log` and `max_constraint_drift_m` start afresh.
        Raises ValueError for a body below ground or a distance beyond the cable length.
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
            if len(rotors) != 4 or not all(math.isfinite(v) for v in rotors):
                raise ValueError("set_state: rotor_thrust_n needs 4 finite values")
        self._x = np.array(vals + rotors)
        self._t = float(t_s)
        self.event_log = []
        self.max_constraint_drift_m = 0.0
        self._taut = d >= ln * (1.0 - 1e-9) and not self._cut
        self._lg = vals[_PL + 2] <= _GROUND_TOL_M and vals[_VL + 2] <= 0.0
        self._ug = vals[_P + 2] <= _GROUND_TOL_M and vals[_V + 2] <= 0.0
        self._ls = True
        self._sd = (0.0, 0.0)
        x = self._x
        if self._ug:
            x[_P + 2] = 0.0
            x[_V:_V + 3] = 0.0
            x[_W:_W + 3] = 0.0
        if self._lg:
            x[_PL + 2] = 0.0
            x[_VL + 2] = 0.0
            self._set_slip_from_velocity()
        if self._taut:
            e = self._rel_normal_speed()
            if e > 0.0:
                self._cable_jerk()
            elif e < -1e-12:
                self._taut = False  # straight but the bodies approach: the cable goes slack at once
            if self._taut:
                K.project_taut(self._x, self._P, self._M)
        self._U[:] = 0.0
        self._u_disturbed = False
        self._settle_modes()

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def kinematics(self) -> tuple[float, ...]:
        """(t_s, UAV pos ENU 3, vel ENU 3, quat wxyz 4, omega FLU 3, load pos ENU 3, vel ENU 3) as
        plain floats, the values of `state` without its accelerations and forces (those cost a
        derivative evaluation; a measurement at the control rate needs none of them)."""
        return (self._t, *self._x[:19].tolist())

    @property
    def state(self) -> PlantState:
        t, nrm = K.deriv(self._x, self._P, self._M, self._U, self._dx)
        x = self._x.tolist()
        dx = self._dx
        taut = self._taut
        lg = self._lg
        return PlantState(
            t_s=self._t,
            uav_pos_enu_m=(x[0], x[1], x[2]),
            uav_vel_enu_m_s=(x[3], x[4], x[5]),
            uav_quat_wxyz=(x[6], x[7], x[8], x[9]),
            uav_omega_flu_rad_s=(x[10], x[11], x[12]),
            load_pos_enu_m=(x[13], x[14], x[15]),
            load_vel_enu_m_s=(x[16], x[17], x[18]),
            cable_taut=taut,
            cable_tension_n=float(t) if taut else 0.0,
            load_on_ground=lg,
            uav_on_ground=self._ug,
            rotor_thrust_n=(x[19], x[20], x[21], x[22]),
            cable_cut=self._cut,
            load_normal_force_n=float(nrm) if lg else 0.0,
            uav_acc_enu_m_s2=(float(dx[3]), float(dx[4]), float(dx[5])),
            load_acc_enu_m_s2=(float(dx[16]), float(dx[17]), float(dx[18])),
        )

    # ------------------------------------------------------------------ faults and disturbances
    def set_disturbance(self, disturbance: Disturbance | None) -> None:
        self.disturbance = disturbance
        if disturbance is None:
            self._U[9:18] = 0.0
            self._u_disturbed = False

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
        self._eta_list[index] = float(eta)

    # ------------------------------------------------------------------ stepping
    def step_rotors(self, rotor_cmd: Sequence[float], n_steps: int = 1) -> None:
        """Advance n_steps physics steps with normalised rotor commands (clamped to 0..1) held."""
        if len(rotor_cmd) != 4:
            raise ValueError("step_rotors needs 4 rotor commands")
        tmax = self.params.max_thrust_per_rotor_n
        e = self._eta_list
        a, b, c, d = rotor_cmd
        self._U[0:5] = (0.0, min(1.0, max(0.0, a)) * tmax * e[0], min(1.0, max(0.0, b)) * tmax * e[1],
                        min(1.0, max(0.0, c)) * tmax * e[2], min(1.0, max(0.0, d)) * tmax * e[3])
        self.advance_with_kernel(n_steps, None, False)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, P, M, U, eta): the state, parameters, modes, inputs and motor efficiencies the
        compiled steps read and write, for a caller that runs `_kernels.fast_steps` or
        `inner_steps` itself (the disturbance rows from `disturbance_ahead`; then
        `kernel_advanced`)."""
        return self._x, self._P, self._M, self._U, self._eta

    def disturbance_ahead(self, n: int) -> np.ndarray | None:
        """Up to n of the next steps' disturbance rows (force ENU, torque FLU, load force ENU),
        read ahead, not drawn for good (`kernel_advanced` hands out those used), for a caller that
        runs the fast steps itself: an empty block with no disturbance (and none left in the
        inputs), None when the disturbance cannot be read ahead (disturbance.ReadAheadDisturbance)."""
        d = self.disturbance
        if d is None:
            return None if self._u_disturbed else _NO_D[:0]
        if self._read_ahead[0] is not d:
            self._read_ahead = (d, isinstance(d, ReadAheadDisturbance))
        if not self._read_ahead[1]:
            return None
        b = cast(ReadAheadDisturbance, d).peek_block(self.dt_s, n)
        if type(b) is np.ndarray and b.dtype == np.float64:
            return b
        return np.asarray(b, dtype=float).reshape(-1, 9)

    def kernel_advanced(self, t_s: float, max_drift_m: float, disturbed_steps: int = 0) -> None:
        """After fast steps taken by a caller on `kernel_arrays` (none stopped at an event): the
        plant's time, the largest constraint drift they had, and the disturbance rows they used
        (the first `disturbed_steps` of `disturbance_ahead`'s)."""
        self._t = t_s
        if max_drift_m > self.max_constraint_drift_m:
            self.max_constraint_drift_m = float(max_drift_m)
        if disturbed_steps:  # rows disturbance_ahead read ahead
            cast(ReadAheadDisturbance, self.disturbance).skip(disturbed_steps)
            self._u_disturbed = True

    def wrench_constants(self) -> tuple[float, float]:
        """(arm / √2, torque_to_thrust_m): how `step_wrench` splits a wrench into rotor thrusts."""
        params = self.params
        if params is not self._wrench_params:  # once per params
            self._wrench_params = params
            self._wrench_sc = (params.arm_length_m / math.sqrt(2.0), params.torque_to_thrust_m)
        return self._wrench_sc

    def step_wrench(self, thrust_n: float, torque_flu_nm: Sequence[float] = ZERO3, n_steps: int = 1) -> None:
        """Advance with an ideal collective thrust (along body z, N) and body torque (FLU, N·m),
        bypassing motors and mixer (the paper's torque-level input). Rotor states are set to the
        thrusts that would produce this wrench (unsaturated), for reporting only."""
        a, b, c = torque_flu_nm  # unpacked, not a generator: the torque path calls this every control step
        tx, ty, tz = float(a), float(b), float(c)
        f = float(thrust_n)
        self._x[_T:_T + 4] = K.split_wrench(*self.wrench_constants(), f, tx, ty, tz)
        U = self._U
        U[0] = 1.0
        U[5], U[6], U[7], U[8] = f, tx, ty, tz
        self.advance_with_kernel(n_steps, None, False)

    def wrench_accelerations(self, thrust_n: float, torque_flu_nm: Sequence[float] = ZERO3
                             ) -> tuple[Vec3, Vec3, Vec3, float, bool]:
        """Accelerations the current state would have under an ideal wrench input, without stepping:
        (uav_acc_enu_m_s2, load_acc_enu_m_s2, omega_dot_flu_rad_s2, cable_tension_n, cable_taut).
        The disturbance last sampled is included. The plant's state and modes are left unchanged."""
        saved = (self._M.copy(), self._U.copy(), list(self.event_log), self._x.copy())
        try:
            tx, ty, tz = (float(v) for v in torque_flu_nm)
            self._U[0] = 1.0
            self._U[5:9] = (float(thrust_n), tx, ty, tz)
            self._settle_modes()
            dx = np.zeros(_N)
            t, _ = K.deriv(self._x, self._P, self._M, self._U, dx)
            taut = self._taut
        finally:
            self._M, self._U, self.event_log, self._x = saved
        d = dx.tolist()
        return ((d[3], d[4], d[5]), (d[16], d[17], d[18]), (d[10], d[11], d[12]),
                float(t) if taut else 0.0, taut)

    # ------------------------------------------------------------------ internals
    def _disturbance_block(self, n: int) -> np.ndarray:
        """Disturbance samples for the next n steps (rows: force ENU, torque FLU, load force ENU),
        drawn in step order at t_k = t + k·dt — the same draws as one `sample` call per step."""
        d = self.disturbance
        assert d is not None  # only called when a disturbance is set (see advance_with_kernel)
        h = self.dt_s
        block = getattr(d, "sample_block", None)
        if block is not None:
            b = block(self._t, h, n, self.rng)
            if type(b) is np.ndarray and b.dtype == np.float64 and b.shape == (n, 9):
                return b  # every control period of a buffered disturbance (Monte Carlo's OU): as it is
            return np.asarray(b, dtype=float).reshape(n, 9)
        out = np.empty((n, 9))
        t0 = self._t
        for k in range(n):
            smp: DisturbanceSample = d.sample(t0 + k * h, h, self.rng)
            out[k] = (*smp.force_enu_n, *smp.torque_flu_nm, *smp.load_force_enu_n)
        return out

    def advance_with_kernel(self, n_steps: int, kernel: StepKernel | None, kernel_sets_inputs: bool) -> None:
        """n_steps physics steps, run by `kernel` while no mode changes or event happens; a step the
        kernel stops at (status != 0) is redone by the Python event logic here. With
        `kernel_sets_inputs` the kernel has already written that step's inputs (controller output
        and disturbance) into U; otherwise the step's disturbance row is copied in first. Kernel
        None: the held inputs (`_kernels.fast_steps`, called directly; step_rotors, step_wrench).
        Without a disturbance, one chunk; with one, chunks of at most 1024 steps, each with its
        block of disturbance samples drawn as the chunk is reached (in step order). This runs
        every control period: no generator, no wrapper layer that is not needed."""
        left = int(n_steps)
        if self.disturbance is None:
            if self._u_disturbed:
                self._U[9:18] = 0.0
                self._u_disturbed = False
            if left > 0:
                self._chunk(left, _NO_D, False, kernel, kernel_sets_inputs)
            return
        self._u_disturbed = True
        while left > 0:
            m = left if left < _D_CHUNK else _D_CHUNK
            self._chunk(m, self._disturbance_block(m), True, kernel, kernel_sets_inputs)
            left -= m

    def _chunk(self, m: int, D: np.ndarray, use_d: bool, kernel: StepKernel | None,
               kernel_sets_inputs: bool) -> None:
        """m steps with the disturbance rows D (used when use_d)."""
        h = self.dt_s
        j = 0
        while j < m:
            Dj = D[j:] if j else D
            x, P, M, U = self._x, self._P, self._M, self._U  # x is a new array after a slow step
            if kernel is None:  # the rotor inputs in U already include the motor efficiencies
                done, status, drift = K.fast_steps(x, h, P, M, U, m - j, Dj, use_d)
            else:
                done, status, drift = kernel(x, h, P, M, U, self._eta, m - j, Dj, use_d)
            self._t += done * h
            j += done
            if drift > self.max_constraint_drift_m:
                self.max_constraint_drift_m = float(drift)
            if status != 0:
                if use_d and not kernel_sets_inputs:
                    self._U[9:18] = D[j]
                self._slow_step()
                j += 1

    def _slow_step(self) -> None:
        """One step with mode switching and event location (inputs in self._U already sampled)."""
        self._settle_modes()
        remaining = self.dt_s
        events = 0
        while remaining > 0.0:
            x0 = self._x
            x1 = K.rk4(x0, remaining, self._P, self._M, self._U)
            ev = self._violations(x1)
            if ev is None or events >= _MAX_EVENTS_PER_STEP:
                self._x = x1
                self._t += remaining
                break
            frac, x_ev, kind = self._locate(x0, remaining, ev)
            self._x = x_ev
            self._t += frac * remaining
            remaining -= frac * remaining
            self._handle_event(kind)
            self._settle_modes()
            events += 1
            if remaining <= 1e-15:
                break
        drift = K.after_step(self._x, self._P, self._M)
        if drift > self.max_constraint_drift_m:
            self.max_constraint_drift_m = float(drift)

    def _event_fns(self, x: np.ndarray) -> list[tuple[str, float]]:
        """Event functions; a positive value is a violation (the event happened). Must match
        _kernels.any_event."""
        out = []
        ln = self.params.cable_length_m
        if not self._taut and not self._cut:
            d2 = (x[0] - x[13]) ** 2 + (x[1] - x[14]) ** 2 + (x[2] - x[15]) ** 2
            out.append(("taut", float((d2 - ln * ln) / (2.0 * ln))))
        if not self._lg:
            out.append(("load_touchdown", float(-x[15])))
        if not self._ug:
            out.append(("uav_touchdown", float(-x[2])))
        if self._lg and not self._ls:
            sd = self._sd
            out.append(("load_stop", float(-(x[16] * sd[0] + x[17] * sd[1]))))
        return out

    _EVENT_TOL: ClassVar[dict[str, float]] = {"taut": 1e-12, "load_touchdown": _GROUND_TOL_M * 0.1,
                                              "uav_touchdown": _GROUND_TOL_M * 0.1, "load_stop": 0.0}

    def _violations(self, x1: np.ndarray) -> list[str] | None:
        hits = [k for k, v in self._event_fns(x1) if v > self._EVENT_TOL[k]]
        return hits or None

    def _locate(self, x0: np.ndarray, h: float, kinds: list[str]) -> tuple[float, np.ndarray, str]:
        """Earliest event among `kinds` inside [0, h]: regula falsi (Illinois) on the RK4 map."""
        best: tuple[float, np.ndarray | None, str] = (1.0, None, kinds[0])
        for kind in kinds:
            def g(s: float, kind: str = kind) -> tuple[float, np.ndarray]:
                xs = K.rk4(x0, s * h, self._P, self._M, self._U) if s > 0.0 else x0.copy()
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
            x[_V:_V + 3] = 0.0
            x[_W:_W + 3] = 0.0
            self._ug = True
            if self._taut and self._rel_normal_speed() > 0.0:
                self._cable_jerk()
        elif kind == "load_stop":
            x[_VL] = 0.0
            x[_VL + 1] = 0.0
            self._ls = True

    def _rel_normal_speed(self) -> float:
        """(v − v_l)·n with n the unit vector from the load to the UAV; > 0 means separating."""
        x = self._x.tolist()
        dx, dy, dz = x[0] - x[13], x[1] - x[14], x[2] - x[15]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        return ((x[3] - x[16]) * dx + (x[4] - x[17]) * dy + (x[5] - x[18]) * dz) / d

    def _unit_n(self) -> tuple[float, float, float]:
        x = self._x.tolist()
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
            a11, a12, b1 = nz * inv_l, inv_l, -float(x[_VL + 2])
            a21, a22, b2 = inv_v + inv_l, nz * inv_l, e
            det = a11 * a22 - a12 * a21
            jc = max((b1 * a22 - a12 * b2) / det, 0.0)
            jg = max((a11 * b2 - a21 * b1) / det, 0.0)
        for i, n in enumerate((nx, ny, nz)):
            x[_V + i] -= jc * n * inv_v
            x[_VL + i] += jc * n * inv_l
        x[_VL + 2] += jg * inv_l
        if self._lg and x[_VL + 2] > 0.0:
            self._lg = False
            self._ls = True
            self._sd = (0.0, 0.0)
            self.event_log.append((self._t, "load_liftoff"))
        if self._lg:
            x[_VL + 2] = 0.0
            self._set_slip_from_velocity()

    def _load_impact(self) -> None:
        """Load hits the ground: inelastic normal impulse (with the taut cable sharing it) and a
        Coulomb friction impulse that reduces the horizontal speed by at most mu·J_g/m_l."""
        x = self._x
        m_v, m_l = self.params.m_v_kg, self.params.m_l_kg
        x[_PL + 2] = 0.0
        vlz = float(x[_VL + 2])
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
            self._sd = (float(x[_VL] / hs), float(x[_VL + 1] / hs))
        else:
            x[_VL] = 0.0
            x[_VL + 1] = 0.0
            self._ls = True
            self._sd = (0.0, 0.0)

    def _settle_modes(self) -> None:
        """Switch the discrete modes whose consistency conditions fail at the current state
        (conditions in _kernels.mode_violation)."""
        for _ in range(8):
            if self._ug and self._lg and self._taut:
                self._taut = False
            t, nrm = K.deriv(self._x, self._P, self._M, self._U, self._dx)
            code = K.mode_violation(self._x, self._P, self._M, self._U, t, nrm)
            if code == 0:
                break
            if code == 1:
                self._taut = False
                self.event_log.append((self._t, "slack"))
            elif code == 2:
                self._lg = False
                self._ls = True
                self._sd = (0.0, 0.0)
                self.event_log.append((self._t, "load_liftoff"))
            elif code == 3:
                x = self._x
                fx = float(self._U[15] - self.params.load_drag_coeff_n_s_m * x[_VL])
                fy = float(self._U[16] - self.params.load_drag_coeff_n_s_m * x[_VL + 1])
                if self._taut:
                    nx, ny, _ = self._unit_n()
                    fx += t * nx
                    fy += t * ny
                ft = math.hypot(fx, fy)
                self._ls = False
                self._sd = (fx / ft, fy / ft)
                self.event_log.append((self._t, "load_slip"))
            else:
                self._ug = False
                self.event_log.append((self._t, "uav_takeoff"))

    def _project_positions(self) -> None:
        x = self._x
        ln = self.params.cable_length_m
        nx, ny, nz = self._unit_n()
        err = math.dist(x[0:3], x[13:16]) - ln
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
