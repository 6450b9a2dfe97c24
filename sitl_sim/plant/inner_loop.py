"""A PX4-like inner loop: the part of the autopilot the simulator stands in for.

attitude setpoint (quaternion, FLU→ENU) + normalised thrust
  → quaternion-error P controller with PX4's roll/pitch-first yaw weighting (MC_ROLL_P, …, MC_YAW_WEIGHT)
  → body-rate setpoint (+ feed-forward), limited by MC_*RATE_MAX
  → rate PID with feed-forward (MC_ROLLRATE_P/I/D/FF/K, integrator limits MC_RR_INT_LIM, …,
    D on the low-passed derivative of the low-passed gyro, IMU_DGYRO_CUTOFF)
  → normalised torque → mixer (PX4 quad-X allocation, normalised like PX4's, with airmode-off
    desaturation: reduce thrust, then roll/pitch, then yaw) → rotor commands 0..1 → plant.

The rate loop runs once per gyro sample (IMU_INTEG_RATE, 250 Hz: every 4th 1 ms physics step) on
the gyro low-passed at IMU_GYRO_CUTOFF, its D term on the derivative of that low-passed rate,
itself low-passed at IMU_DGYRO_CUTOFF (PX4's filters: 2nd-order Butterworth on the gyro, first
order on its derivative; measured sample by sample against the real PX4, sitl_sim.hil.rate_trace),
and its motor commands are held until the next sample, as PX4's outputs reach a lockstep simulator.
The thrust curve is linear (PX4 THR_MDL_FAC = 0): thrust_n = thrust_norm · max_total_thrust_n;
its hover value is MPC_THR_HOVER.
The rate integrators are frozen while the UAV stands on the ground (PX4 freezes them when landed).
Pure: no I/O. Frames: ENU/FLU; PX4's FRD signs do not appear here (the rate loop is symmetric).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from sitl_sim.plant import _kernels as K
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.physics import Plant
from sitl_sim.plant.types import ZERO3, QuatWXYZ, Vec3

__all__ = ["PX4_STOCK_GAINS", "InnerLoopGains", "InnerLoopSim", "ThrustCurve", "gain_array", "mix_normalised"]

@dataclass(frozen=True)
class InnerLoopGains:
    """PX4 multicopter attitude/rate parameters (rates in rad/s here; PX4's *_MAX are deg/s).

    The defaults are PX4's stock multicopter values re-tuned for the paper vehicle (0.7 kg,
    J = diag(0.005, 0.007, 0.006) kg·m², 4.6 N rotors on 0.17 m arms, 25 ms motor lag) the way the
    PX4 multicopter PID tuning guide tunes a small quad, inside PX4's parameter ranges (docs/physics.md
    has the rule): roll/pitch rate P 0.15 → 0.4, D 0.003 → 0.006 (I stock), attitude P 6.5 → 12 (the
    top of PX4's range). Yaw, the I gains and the limits are PX4's stock values. Measured with PX4's
    rate loop (250 Hz, gyro 40 Hz, D term on the filtered gyro's derivative at 20 Hz, which
    reproduces a real PX4's torque sample by sample): 10 → 90 % rise of a 10° roll/pitch step
    0.128–0.146 s, ≤ 1.5 % overshoot (stock 0.22–0.24 s); a 1 rad/s roll/pitch-rate step rises in
    17–22 ms with 19–31 % overshoot (the real PX4 on the same physics: 16 ms, 31 %) and, on roll,
    rings at ~16 Hz for ~0.4 s, as PX4 does: little gain margin left (MC_*RATE_K 1.1 still settles,
    1.15 no longer within 1 s). (With the D term on the unfiltered gyro: 13–18 % and K 1.5 settled;
    on the earlier loop run every 1 ms on the true rate: 0.120–0.128 s, rate step 33–37 ms with
    1.1 % overshoot, clean up to K 6, attitude −3 dB ≈ 16.7 rad/s.) `PX4_STOCK_GAINS` keeps PX4's
    own defaults.
    """

    MC_ROLL_P: float = 12.0
    MC_PITCH_P: float = 12.0
    MC_YAW_P: float = 2.8
    MC_YAW_WEIGHT: float = 0.4
    MC_ROLLRATE_P: float = 0.4
    MC_ROLLRATE_I: float = 0.2
    MC_ROLLRATE_D: float = 0.006
    MC_ROLLRATE_FF: float = 0.0
    MC_ROLLRATE_K: float = 1.0
    MC_PITCHRATE_P: float = 0.4
    MC_PITCHRATE_I: float = 0.2
    MC_PITCHRATE_D: float = 0.006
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
    # PX4's rate-loop timing and filters, at the values this PX4 SITL reports (docs/px4_fidelity.md)
    IMU_DGYRO_CUTOFF: float = 20.0  # Hz, first-order low-pass on the rate derivative of the D term
    IMU_GYRO_CUTOFF: float = 40.0  # Hz, 2nd-order low-pass on the rate the P and I terms see
    IMU_INTEG_RATE: float = 250.0  # Hz, rate loop once per gyro sample, output held; <= 0: every step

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


# PX4's own stock multicopter values (before the re-tune above), for comparison and for tests
PX4_STOCK_GAINS = InnerLoopGains(MC_ROLL_P=6.5, MC_PITCH_P=6.5, MC_ROLLRATE_P=0.15, MC_PITCHRATE_P=0.15,
                                 MC_ROLLRATE_D=0.003, MC_PITCHRATE_D=0.003)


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


def attitude_rate_setpoint(q: QuatWXYZ, qd: QuatWXYZ, gains: InnerLoopGains) -> Vec3:
    """PX4's quaternion attitude law: roll/pitch first (reduced attitude), yaw weighted by MC_YAW_WEIGHT."""
    g = gain_array(gains)
    r = K.attitude_rate_sp(*(float(v) for v in q), *(float(v) for v in qd), g[0], g[1], g[2], g[3])
    return (float(r[0]), float(r[1]), float(r[2]))


def mix_normalised(thrust_norm: float, torque_norm: Sequence[float]) -> tuple[float, float, float, float]:
    """PX4-like quad-X allocation of normalised thrust and torque to rotor commands 0..1.

    A unit normalised roll/pitch/yaw torque moves each motor by ±1/√2 (PX4 normalises its
    pseudo-inverse that way). A demand that fits in [0, 1] is allocated unchanged. Otherwise, airmode
    off (the thrust is never raised): the thrust is lowered so the roll/pitch part fits under 1 or,
    when roll/pitch alone span more than the motor range, to the centre 0.5 (what PX4's thrust
    desaturation with its half-gain equilibration reaches; a lower thrust is kept as it is); then
    roll and pitch are scaled together by one factor (the torque direction is kept; PX4 reduces roll
    then pitch one after the other) until they fit around that thrust; then yaw is added, scaled to
    what is left. The outputs are in [0, 1]. Zero thrust allows no torque. E.g. (0.4, (−1, −0.6, 0))
    → thrust 0.4 with roll/pitch scaled by 0.354 (it used to give all four motors 0).
    """
    out = np.zeros(4)
    K.mix(float(thrust_norm), float(torque_norm[0]), float(torque_norm[1]), float(torque_norm[2]), out)
    u = out.tolist()
    return (u[0], u[1], u[2], u[3])


def gain_array(g: InnerLoopGains) -> np.ndarray:
    """The gains as _kernels' G array (its layout is documented there)."""
    yaw_w = min(1.0, max(0.0, g.MC_YAW_WEIGHT))
    kr, kq, ky = g.MC_ROLLRATE_K, g.MC_PITCHRATE_K, g.MC_YAWRATE_K
    return np.array([
        g.MC_ROLL_P, g.MC_PITCH_P, g.MC_YAW_P / yaw_w if yaw_w > 1e-4 else g.MC_YAW_P, yaw_w,
        g.MC_ROLLRATE_P * kr, g.MC_PITCHRATE_P * kq, g.MC_YAWRATE_P * ky,
        g.MC_ROLLRATE_I * kr, g.MC_PITCHRATE_I * kq, g.MC_YAWRATE_I * ky,
        g.MC_ROLLRATE_D * kr, g.MC_PITCHRATE_D * kq, g.MC_YAWRATE_D * ky,
        g.MC_ROLLRATE_FF, g.MC_PITCHRATE_FF, g.MC_YAWRATE_FF,
        g.MC_RR_INT_LIM, g.MC_PR_INT_LIM, g.MC_YR_INT_LIM,
        math.radians(g.MC_ROLLRATE_MAX), math.radians(g.MC_PITCHRATE_MAX), math.radians(g.MC_YAWRATE_MAX),
        g.IMU_DGYRO_CUTOFF, g.IMU_GYRO_CUTOFF, 1.0 / g.IMU_INTEG_RATE if g.IMU_INTEG_RATE > 0.0 else 0.0,
    ])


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

    @property
    def gains(self) -> InnerLoopGains:
        return self._gains

    @gains.setter
    def gains(self, g: InnerLoopGains) -> None:
        self._gains = g
        self._G = gain_array(g)

    def reset(self) -> None:
        """Clear the rate integrators and the filters; the rate loop updates at the next step."""
        self._S = np.zeros(K.N_S)
        self._last = np.zeros(10)
        self._qd = np.array([1.0, 0.0, 0.0, 0.0])
        self._q = (1.0, 0.0, 0.0, 0.0)  # the setpoint the next kernel call writes into _qd
        self._sp = np.zeros(3)
        self._sp_nonzero = False  # _sp may hold a non-zero feed-forward (else step_attitude skips zeroing it)
        self._last_steps: tuple[float, int, float] = (-1.0, 0, 0.0)

    @property
    def _int(self) -> list[float]:
        return [float(v) for v in self._S[K.S_INT:K.S_INT + 3]]

    @property
    def last_rate_sp_flu_rad_s(self) -> Vec3:
        v = self._last.tolist()
        return (v[0], v[1], v[2])

    @property
    def last_torque_norm(self) -> Vec3:
        v = self._last.tolist()
        return (v[3], v[4], v[5])

    @property
    def last_rotor_cmd(self) -> tuple[float, float, float, float]:
        v = self._last.tolist()
        return (v[6], v[7], v[8], v[9])

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(G, S, qd, sp, last): the gains, state, attitude setpoint, rate feed-forward and last
        outputs `_kernels.inner_steps` reads and writes, for a caller that runs it itself."""
        return self._G, self._S, self._qd, self._sp, self._last

    @property
    def holds_rate_ff(self) -> bool:
        """Whether the rate feed-forward array may hold non-zero values (a step_attitude
        without feed-forward zeroes it first)."""
        return self._sp_nonzero

    def _n_steps(self, duration_s: float) -> int:
        last = self._last_steps  # (duration_s, steps, dt_s) of the last call: every control period the same
        if duration_s == last[0] and self._plant.dt_s == last[2]:
            return last[1]
        if not math.isfinite(duration_s) or duration_s < 0.0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s!r}")
        n = round(duration_s / self._plant.dt_s)
        self._last_steps = (duration_s, n, self._plant.dt_s)
        return n

    def step_attitude(self, quat_wxyz: Sequence[float], thrust_norm: float, duration_s: float,
                      body_rate_ff_flu_rad_s: Sequence[float] = ZERO3) -> None:
        """Hold an attitude setpoint (FLU→ENU) and normalised thrust for duration_s (rounded to steps)."""
        w, x, y, z = quat_wxyz
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not n > 0.0 or not math.isfinite(n):
            raise ValueError("quat_wxyz must be a finite non-zero 4-vector")
        # the unit setpoint goes to the kernel as four floats (it writes _qd): a numpy slice
        # assignment from Python costs more than the kernel's arguments
        self._q = (w / n, x / n, y / n, z / n)
        if body_rate_ff_flu_rad_s is not ZERO3 or self._sp_nonzero:  # the array holds zeros already
            self._sp[:] = body_rate_ff_flu_rad_s
            self._sp_nonzero = body_rate_ff_flu_rad_s is not ZERO3
        self._run(True, float(thrust_norm), self._n_steps(duration_s))

    def step_rates(self, omega_flu_rad_s: Sequence[float], thrust_norm: float, duration_s: float) -> None:
        """Hold a body-rate setpoint (FLU, rad/s) and normalised thrust for duration_s."""
        self._sp[:] = omega_flu_rad_s
        self._sp_nonzero = True
        self._run(False, float(thrust_norm), self._n_steps(duration_s))

    def _run(self, use_att: bool, thr: float, n: int) -> None:
        # the setpoint _kernel reads (a bound method made once, not a closure made every call)
        self._use_att = use_att
        self._thr = thr
        self._tmax = self._plant.params.max_thrust_per_rotor_n
        self._plant.advance_with_kernel(n, self._kernel, True)

    def _kernel(self, x: np.ndarray, h: float, P: np.ndarray, M: np.ndarray, U: np.ndarray, eta: np.ndarray,
                m: int, D: np.ndarray, use_d: bool) -> tuple[int, int, float]:
        """The plant's stepping kernel (`physics.StepKernel`) for the setpoint of the last `_run`:
        the controller runs inside it, so a step it stops at has its inputs in U already; k0, the
        plant's step number, puts the rate loop's samples at fixed times."""
        k0 = round(self._plant.t_s / h)
        qw, qx, qy, qz = self._q
        return K.inner_steps(x, h, P, M, U, m, self._use_att, qw, qx, qy, qz, self._qd, self._sp,  # type: ignore[no-any-return]
                             self._thr, self._G, self._S, self._tmax, eta, self._last, D, use_d, k0)
