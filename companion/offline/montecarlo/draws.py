"""The random draws of one Monte Carlo run: its Generator, the perturbed plant, the input
disturbance.

Run i draws everything from `SeedSequence(seed, spawn_key=(i,))` (the i-th child of
`SeedSequence(seed).spawn(...)`), so run i is the same whatever the number of workers, the
engine, the order runs finish in, and whichever controller flies it.

- parameter uncertainty: each perturbed plant parameter gets x' = x + N(0, σ²),
  σ = |x|·10^(−snr_db/20) (≈ 1.8 % at 35 dB); the controllers keep the nominal values;
- input disturbance on the UAV (force ENU N, torque FLU N·m): none | constant (one draw per run)
  | white (sitl_sim's white noise, a new draw every control period, held) | ou
  (Ornstein-Uhlenbeck, time constant tau_s), on the run's own Generator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from companion.jit import jit
from sitl_sim.plant.disturbance import ConstantDisturbance, DisturbanceSample, WhiteNoiseDisturbance

DEFAULT_SNR_DB = 35.0
PERTURBABLE = ("m_v", "m_l", "cable_length", "inertia")


def snr_sigma(x: float, snr_db: float) -> float:
    """σ of white noise at `snr_db` on a value x: |x|·10^(−snr_db/20)."""
    return float(abs(x) * 10.0 ** (-snr_db / 20.0))


def run_generator(seed: int, run_index: int, runs: int) -> np.random.Generator:
    """The Generator of run `run_index` (of `runs`): the child `SeedSequence(seed).spawn(runs)
    [run_index]`, built directly (spawn_key = (index,)); it does not depend on `runs`, which only
    bounds the index (so a resumed study may ask for more runs)."""
    if not 0 <= run_index < runs:
        raise ValueError(f"run index {run_index} outside 0..{runs - 1}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run_index,))))


def perturb_params(params: Any, rng: np.random.Generator, snr_db: float = DEFAULT_SNR_DB,
                   perturb: Sequence[str] = PERTURBABLE) -> Any:
    """`params` (a VehicleParams) with m_v, m_l, cable length and the J_v diagonal perturbed
    (only those named in `perturb`; six normals are drawn either way, so the draws of the other
    parameters do not depend on the selection)."""
    z = rng.standard_normal(6)
    j = params.inertia_diag_kg_m2
    on = set(perturb)

    def pert(x: float, k: int, name: str) -> float:
        return x + snr_sigma(x, snr_db) * float(z[k]) if name in on else x

    return replace(
        params,
        m_v_kg=pert(params.m_v_kg, 0, "m_v"),
        m_l_kg=pert(params.m_l_kg, 1, "m_l"),
        cable_length_m=pert(params.cable_length_m, 2, "cable_length"),
        inertia_diag_kg_m2=tuple(pert(j[k], 3 + k, "inertia") for k in range(3)),
    )


def _ou_run_py(x: np.ndarray, a: float, c: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
    """out[k, :6] = x_k; x_{k+1} = a x_k + c z_k, in place on x (the OU recursion, one IEEE
    multiply-add per element, so the JIT and plain versions agree bit for bit)."""
    for k in range(z.shape[0]):
        for i in range(6):
            out[k, i] = x[i]
            x[i] = a * x[i] + c[i] * z[k, i]


_ou_run: Callable[[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray], None] = jit(_ou_run_py)


def _row(s: DisturbanceSample) -> np.ndarray:
    return np.array([*s.force_enu_n, *s.torque_flu_nm, *s.load_force_enu_n], dtype=float)


class HeldDisturbance:
    """Another disturbance sampled once every `hold_s` (the control period) and held in between:
    Monte Carlo's "white" model is sitl_sim's WhiteNoiseDisturbance held per control period.
    `sample_block` gives exactly the values of the same `sample` calls."""

    def __init__(self, inner: Any, hold_s: float, rng: np.random.Generator) -> None:
        self.inner, self.hold_s, self.rng = inner, hold_s, rng
        self._next_t = -math.inf
        self._row = np.zeros(9)

    def _at(self, t_s: float, dt_s: float) -> np.ndarray:
        if t_s >= self._next_t - 1e-12:
            self._row = _row(self.inner.sample(t_s, dt_s, self.rng))
            self._next_t = (t_s if self._next_t == -math.inf else self._next_t) + self.hold_s
        return self._row

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.stack([self._at(t0_s + k * dt_s, dt_s) for k in range(n)])

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        r = self._at(t_s, dt_s).tolist()
        return DisturbanceSample(force_enu_n=(r[0], r[1], r[2]), torque_flu_nm=(r[3], r[4], r[5]),
                                 load_force_enu_n=(r[6], r[7], r[8]))


class OUDisturbance:
    """Ornstein-Uhlenbeck (first-order Gauss-Markov) force and torque on the UAV: per axis
    x' = −x/τ + noise, stationary standard deviation σ, started from its stationary law and
    propagated exactly per physics step (x ← a x + σ√(1−a²) n, a = e^(−dt/τ)). Each `sample`
    call returns the current value, then advances one step; `sample_block` gives exactly the
    values of the same calls. (sitl_sim.plant.disturbance has no coloured noise.)

    The plant asks for a block per control period (10 steps); the values are made `BUFFER_STEPS`
    at a time and handed out in order: the same normal draws from the run's own generator in the
    same order, the same recursion, so the same numbers as one block per call. A call with
    another step than the buffer's rewinds to the first value not handed out and goes on from
    there (never seen in a run: the plant's step is fixed)."""

    BUFFER_STEPS = 512

    def __init__(self, force_sigma_n: float, torque_sigma_nm: float, tau_s: float,
                 rng: np.random.Generator) -> None:
        self.sig = np.array([force_sigma_n] * 3 + [torque_sigma_nm] * 3, dtype=float)
        self.tau_s = tau_s
        self.rng = rng
        self.x = self.sig * rng.standard_normal(6)
        self._dt: float | None = None
        self._a = 0.0
        self._c = np.zeros(6)
        self._buf = np.zeros((0, 9))
        self._used = 0
        self._x0 = self.x.copy()  # the state and generator at the buffer's start (to rewind)
        self._rng0: Mapping[str, Any] = rng.bit_generator.state

    def _coef(self, dt_s: float) -> None:
        a = math.exp(-dt_s / self.tau_s)
        self._dt = dt_s
        self._a = a
        self._c = self.sig * math.sqrt(1.0 - a * a)

    def _step(self, dt_s: float) -> None:
        """Values for steps of dt_s from here on: another step than the buffer's rewinds to the
        first value not handed out and takes the new step's coefficients."""
        if dt_s != self._dt:
            if self._dt is not None:
                self._rewind()
            self._coef(dt_s)

    def _rewind(self) -> None:
        """Back to the first value not handed out: replay the used part of the buffer."""
        used = self._used
        self.x[:] = self._x0
        self.rng.bit_generator.state = self._rng0
        if used:
            z = self.rng.standard_normal((used, 6))
            _ou_run(self.x, self._a, self._c, z, np.zeros((used, 9)))
        self._buf = np.zeros((0, 9))
        self._used = 0

    def _refill(self, n: int) -> None:
        m = max(n, self.BUFFER_STEPS)
        self._x0 = self.x.copy()
        self._rng0 = self.rng.bit_generator.state
        z = self.rng.standard_normal((m, 6))
        out = np.zeros((m, 9))
        _ou_run(self.x, self._a, self._c, z, out)
        self._buf = out
        self._used = 0

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        used = self._used
        if dt_s == self._dt and used + n <= len(self._buf):  # every control period: a view of the buffer
            self._used = used + n
            return self._buf[used:used + n]
        self._step(dt_s)
        if self._used + n > self._buf.shape[0]:
            left = self._buf[self._used:]
            if left.shape[0]:  # the rest of this buffer first, then a fresh one
                k = left.shape[0]
                self._used = self._buf.shape[0]
                self._refill(n - k)
                head = self._buf[: n - k]
                self._used = n - k
                return np.concatenate([left, head])
            self._refill(n)
        out = self._buf[self._used:self._used + n]
        self._used += n
        return out

    def peek_block(self, dt_s: float, n: int) -> np.ndarray:
        """Up to n of the next values (what `sample_block` gives next), not handed out: the rest
        of the buffer (a fresh one when it is used up); `skip(k)` hands out the first k. The
        values do not depend on how they are read (one generator's normal draws in order)."""
        self._step(dt_s)
        if self._used >= self._buf.shape[0]:
            self._refill(n)
        return self._buf[self._used:self._used + n]

    def skip(self, n: int) -> None:
        if not 0 <= n <= self._buf.shape[0] - self._used:
            raise ValueError(f"skip({n}): only {self._buf.shape[0] - self._used} values were read ahead")
        self._used += n

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        r = self.sample_block(t_s, dt_s, 1, rng)[0].tolist()
        return DisturbanceSample(force_enu_n=(r[0], r[1], r[2]), torque_flu_nm=(r[3], r[4], r[5]))


def make_disturbance(model: str, force_sigma_n: float, torque_sigma_nm: float, tau_s: float,
                     control_dt_s: float, rng: np.random.Generator) -> Any:
    """The input disturbance of one run: `model` none | constant (one draw per run, held) |
    white (a draw per control period) | ou (Ornstein-Uhlenbeck, time constant tau_s), with
    per-axis standard deviations on the UAV force (N, ENU) and torque (N·m, FLU)."""
    own = np.random.Generator(np.random.PCG64(int(rng.integers(0, 2**63))))
    if model == "none":
        return None
    if model == "constant":
        f = (force_sigma_n * own.standard_normal(3)).tolist()
        tq = (torque_sigma_nm * own.standard_normal(3)).tolist()
        return ConstantDisturbance(force_enu_n=(f[0], f[1], f[2]), torque_flu_nm=(tq[0], tq[1], tq[2]))
    if model == "white":
        white = WhiteNoiseDisturbance(force_std_n=(force_sigma_n,) * 3, torque_std_nm=(torque_sigma_nm,) * 3)
        return HeldDisturbance(white, control_dt_s, own)
    if model == "ou":
        return OUDisturbance(force_sigma_n, torque_sigma_nm, tau_s, own)
    raise ValueError(f"unknown disturbance model {model!r}")
