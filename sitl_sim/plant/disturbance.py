"""External disturbances for the plant: force on the UAV (ENU, N), torque on the UAV (FLU, N·m)
and optionally a force on the load (ENU, N).

A disturbance is any object with `sample(t_s, dt_s, rng) -> DisturbanceSample`. The plant calls
it once per physics step (zero-order hold over the step, so RK4 stays deterministic) with its own
seeded `numpy.random.Generator`; a disturbance built with its own `rng` uses that one instead.
Within one stepping call the plant draws the samples of the call's steps (up to 1024 at a time)
before integrating them, in step order, at t_k = t + k·dt; a disturbance must therefore depend
only on (t, dt, rng), not on the plant's state. An optional `sample_block(t0_s, dt_s, n, rng) ->
array (n, 9)` returning exactly the draws of n `sample` calls lets the plant skip the per-step
Python call (Constant and WhiteNoise have one).
Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from sitl_sim.plant.types import ZERO3, Vec3

__all__ = [
    "ZERO_SAMPLE",
    "ConstantDisturbance",
    "Disturbance",
    "DisturbanceSample",
    "GustDisturbance",
    "SumDisturbance",
    "WhiteNoiseDisturbance",
]


@dataclass(frozen=True, slots=True)
class DisturbanceSample:
    force_enu_n: Vec3 = ZERO3
    torque_flu_nm: Vec3 = ZERO3
    load_force_enu_n: Vec3 = ZERO3


ZERO_SAMPLE = DisturbanceSample()


class Disturbance(Protocol):
    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample: ...


def _vec3(v: Sequence[float], name: str) -> Vec3:
    if len(v) != 3:
        raise ValueError(f"{name}: expected 3 components, got {len(v)}")
    return (float(v[0]), float(v[1]), float(v[2]))


@runtime_checkable
class ReadAheadDisturbance(Protocol):
    """A disturbance whose next values can be read before they are handed out: `peek_block(dt_s,
    n)` gives up to n (at least one) of the next steps' rows, the values `sample_block` would
    give next, without handing them out; `skip(k)` hands out the first k of them. For a caller
    that steps the plant itself for a number of steps it learns only as it goes."""

    def peek_block(self, dt_s: float, n: int) -> np.ndarray: ...

    def skip(self, n: int) -> None: ...


@dataclass(frozen=True)
class ConstantDisturbance:
    force_enu_n: Vec3 = ZERO3
    torque_flu_nm: Vec3 = ZERO3
    load_force_enu_n: Vec3 = ZERO3

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.peek_block(dt_s, n)

    def peek_block(self, dt_s: float, n: int) -> np.ndarray:
        row = [*self.force_enu_n, *self.torque_flu_nm, *self.load_force_enu_n]
        return np.tile(np.array(row, dtype=float), (n, 1))

    def skip(self, n: int) -> None:
        return None

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        return DisturbanceSample(_vec3(self.force_enu_n, "force_enu_n"),
                                 _vec3(self.torque_flu_nm, "torque_flu_nm"),
                                 _vec3(self.load_force_enu_n, "load_force_enu_n"))


class WhiteNoiseDisturbance:
    """Zero-mean Gaussian white noise, a new independent draw every physics step.

    `force_std_n` / `torque_std_nm` are per-axis standard deviations of each step's sample (held
    for the step). A continuous white noise of two-sided power spectral density S (unit²/Hz)
    corresponds to a per-step std of sqrt(S / dt).
    """

    def __init__(self, force_std_n: Sequence[float] = ZERO3, torque_std_nm: Sequence[float] = ZERO3,
                 load_force_std_n: Sequence[float] = ZERO3, rng: np.random.Generator | None = None) -> None:
        self.force_std_n = _vec3(force_std_n, "force_std_n")
        self.torque_std_nm = _vec3(torque_std_nm, "torque_std_nm")
        self.load_force_std_n = _vec3(load_force_std_n, "load_force_std_n")
        for v in (*self.force_std_n, *self.torque_std_nm, *self.load_force_std_n):
            if not v >= 0.0:
                raise ValueError("white-noise standard deviations must be >= 0")
        self._rng = rng

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        """n steps at once: the same draws as n calls of `sample` (the Generator fills in order)."""
        z = (self._rng or rng).standard_normal((n, 9))
        out: np.ndarray = z * np.array([*self.force_std_n, *self.torque_std_nm, *self.load_force_std_n])
        return out

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        z = (self._rng or rng).standard_normal(9).tolist()
        f, tq, lf = self.force_std_n, self.torque_std_nm, self.load_force_std_n
        return DisturbanceSample((f[0] * z[0], f[1] * z[1], f[2] * z[2]),
                                 (tq[0] * z[3], tq[1] * z[4], tq[2] * z[5]),
                                 (lf[0] * z[6], lf[1] * z[7], lf[2] * z[8]))


class GustDisturbance:
    """Discrete "1 − cos" gusts on the UAV force, arriving as a Poisson process.

    Each gust has a random horizontal direction (uniform azimuth), a peak magnitude uniform in
    [0.5, 1] × `peak_force_n`, a duration uniform in [0.5, 1.5] × `duration_s`, and a vertical
    component `vertical_fraction` × its horizontal magnitude (random sign). Gusts may overlap.
    """

    def __init__(self, rate_hz: float, peak_force_n: float, duration_s: float, vertical_fraction: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        if rate_hz < 0 or peak_force_n < 0 or duration_s <= 0 or vertical_fraction < 0:
            raise ValueError("gust parameters: need rate_hz >= 0, peak_force_n >= 0, duration_s > 0, "
                             "vertical_fraction >= 0")
        self.rate_hz = float(rate_hz)
        self.peak_force_n = float(peak_force_n)
        self.duration_s = float(duration_s)
        self.vertical_fraction = float(vertical_fraction)
        self._rng = rng
        self._gusts: list[tuple[float, float, float, float, float]] = []  # t0, T, fx, fy, fz
        self._next_t: float | None = None

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        g = self._rng or rng
        if self.rate_hz > 0.0:
            if self._next_t is None:
                self._next_t = t_s + float(g.exponential(1.0 / self.rate_hz))
            while self._next_t <= t_s:
                az = float(g.uniform(0.0, 2.0 * math.pi))
                mag = self.peak_force_n * float(g.uniform(0.5, 1.0))
                dur = self.duration_s * float(g.uniform(0.5, 1.5))
                vz = self.vertical_fraction * mag * (1.0 if g.random() < 0.5 else -1.0)
                self._gusts.append((self._next_t, dur, mag * math.cos(az), mag * math.sin(az), vz))
                self._next_t += float(g.exponential(1.0 / self.rate_hz))
        fx = fy = fz = 0.0
        alive = []
        for gust in self._gusts:
            t0, dur, gx, gy, gz = gust
            tau = t_s - t0
            if tau > dur:
                continue
            alive.append(gust)
            if tau >= 0.0:
                shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / dur))
                fx += shape * gx
                fy += shape * gy
                fz += shape * gz
        self._gusts = alive
        return DisturbanceSample((fx, fy, fz), ZERO3, ZERO3)


class SumDisturbance:
    """The sum of several disturbances."""

    def __init__(self, *parts: Disturbance) -> None:
        self.parts = parts

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> DisturbanceSample:
        f = [0.0, 0.0, 0.0]
        tq = [0.0, 0.0, 0.0]
        lf = [0.0, 0.0, 0.0]
        for p in self.parts:
            s = p.sample(t_s, dt_s, rng)
            for i in range(3):
                f[i] += s.force_enu_n[i]
                tq[i] += s.torque_flu_nm[i]
                lf[i] += s.load_force_enu_n[i]
        return DisturbanceSample((f[0], f[1], f[2]), (tq[0], tq[1], tq[2]), (lf[0], lf[1], lf[2]))
