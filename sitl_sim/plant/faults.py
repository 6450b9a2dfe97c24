"""Fault injection for the simulator: link faults and vehicle faults, as flags and as an API.

Link: packet loss (percent, both directions), latency + jitter (in sim time; outgoing always,
incoming too when not in lockstep, where the releasing setpoint is part of the protocol), a
blackout window [t0, t1) of sim time (nothing in or out). Vehicle: wind gusts ("1 − cos" force
pulses on the UAV, ENU newtons), a cable snap at sim time t, one motor's efficiency reduced
from sim time t. `FaultConfig` is the frozen description (from CLI flags or code);
`FaultInjector` is its run-time state, owned by the server (``sim.faults``), and can be changed
while the simulation runs. Pure apart from calling the plant's fault hooks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitl_sim.plant.types import ZERO3, Vec3


@dataclass(frozen=True, slots=True)
class Gust:
    t0_s: float
    duration_s: float
    peak_force_enu_n: Vec3

    def force_at(self, t_s: float) -> Vec3:
        dt = t_s - self.t0_s
        if dt < 0.0 or dt >= self.duration_s:
            return ZERO3
        s = 0.5 * (1.0 - math.cos(2.0 * math.pi * dt / self.duration_s))
        f = self.peak_force_enu_n
        return (f[0] * s, f[1] * s, f[2] * s)


@dataclass(frozen=True, slots=True)
class MotorFault:
    index: int
    efficiency: float
    t_s: float = 0.0


@dataclass(frozen=True)
class FaultConfig:
    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    blackout_s: tuple[float, float] | None = None
    gusts: tuple[Gust, ...] = ()
    cable_snap_t_s: float | None = None
    motor_faults: tuple[MotorFault, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_pct <= 100.0:
            raise ValueError(f"loss: {self.loss_pct:g} % is not in 0..100")
        if self.latency_ms < 0.0 or self.jitter_ms < 0.0:
            raise ValueError("latency/jitter: must be >= 0 ms")
        if self.blackout_s is not None and not self.blackout_s[0] < self.blackout_s[1]:
            raise ValueError(
                f"blackout: start {self.blackout_s[0]:g} must be before end {self.blackout_s[1]:g}"
            )
        for m in self.motor_faults:
            if not 0 <= m.index <= 3 or not 0.0 <= m.efficiency <= 1.0:
                raise ValueError(
                    f"motor efficiency: motor {m.index} must be 0..3 and eta {m.efficiency:g} in 0..1"
                )


class FaultInjector:
    """Run-time fault state. Link decisions use the server's seeded generator."""

    def __init__(self, config: FaultConfig | None = None) -> None:
        cfg = config or FaultConfig()
        self.loss = cfg.loss_pct / 100.0
        self.latency_s = cfg.latency_ms / 1000.0
        self.jitter_s = cfg.jitter_ms / 1000.0
        self.blackout_s = cfg.blackout_s
        self.gusts: list[Gust] = list(cfg.gusts)
        self.cable_snap_t_s = cfg.cable_snap_t_s
        self.motor_faults: list[MotorFault] = list(cfg.motor_faults)
        self._applied_motor: set[int] = set()
        self.cable_cut = False
        self.on_gusts: Any = None  # called when a gust is added at run time (the server installs the force)
        self.dropped_in = 0
        self.dropped_out = 0

    # -- API ------------------------------------------------------------------------------
    def set_packet_loss(self, fraction: float) -> None:
        if not 0.0 <= fraction <= 1.0:
            raise ValueError("packet loss fraction must be in 0..1")
        self.loss = float(fraction)

    def set_latency(self, latency_s: float, jitter_s: float = 0.0) -> None:
        if latency_s < 0 or jitter_s < 0:
            raise ValueError("latency and jitter must be >= 0")
        self.latency_s, self.jitter_s = float(latency_s), float(jitter_s)

    def set_blackout(self, t0_s: float, t1_s: float) -> None:
        if not t0_s < t1_s:
            raise ValueError("blackout start must be before its end")
        self.blackout_s = (float(t0_s), float(t1_s))

    def add_gust(self, t0_s: float, duration_s: float, peak_force_enu_n: Vec3) -> None:
        if duration_s <= 0:
            raise ValueError("gust duration must be > 0")
        fx, fy, fz = peak_force_enu_n
        self.gusts.append(Gust(float(t0_s), float(duration_s), (float(fx), float(fy), float(fz))))
        if self.on_gusts is not None:
            self.on_gusts()

    def cut_cable_at(self, t_s: float) -> None:
        self.cable_snap_t_s = float(t_s)

    def set_motor_efficiency(self, index: int, efficiency: float, at_t_s: float = 0.0) -> None:
        self.motor_faults.append(MotorFault(int(index), float(efficiency), float(at_t_s)))

    # -- used by the server -------------------------------------------------------------
    def in_blackout(self, t_s: float) -> bool:
        b = self.blackout_s
        return b is not None and b[0] <= t_s < b[1]

    def drop(self, t_s: float, rng: np.random.Generator, incoming: bool) -> bool:
        lost = self.in_blackout(t_s) or (self.loss > 0.0 and rng.random() < self.loss)
        if lost:
            if incoming:
                self.dropped_in += 1
            else:
                self.dropped_out += 1
        return lost

    def rx_delay_s(self, rng: np.random.Generator) -> float:
        """Delay of one incoming message (same law as outgoing; the caller's own generator)."""
        return self.tx_delay_s(rng)

    def tx_delay_s(self, rng: np.random.Generator) -> float:
        if self.latency_s <= 0.0 and self.jitter_s <= 0.0:
            return 0.0
        return max(
            0.0, self.latency_s + (self.jitter_s * float(rng.uniform(-1.0, 1.0)) if self.jitter_s else 0.0)
        )

    def gust_force_enu_n(self, t_s: float) -> Vec3:
        fx = fy = fz = 0.0
        for g in self.gusts:
            f = g.force_at(t_s)
            fx += f[0]
            fy += f[1]
            fz += f[2]
        return (fx, fy, fz)

    def apply_vehicle_faults(self, t_s: float, plant: Any) -> list[str]:
        """Fire due cable-snap / motor faults on the plant; return what happened (for STATUSTEXT)."""
        events: list[str] = []
        if not self.cable_cut and self.cable_snap_t_s is not None and t_s >= self.cable_snap_t_s:
            plant.cut_cable()
            self.cable_cut = True
            events.append("Fault: cable snapped")
        for k, m in enumerate(self.motor_faults):
            if k not in self._applied_motor and t_s >= m.t_s:
                plant.set_motor_efficiency(m.index, m.efficiency)
                self._applied_motor.add(k)
                events.append(f"Fault: motor {m.index + 1} efficiency {m.efficiency:.2f}")
        return events


class GustForce:
    """A plant disturbance that reads the injector's gust list (so gusts can be added at run time)."""

    def __init__(self, injector: FaultInjector) -> None:
        self.injector = injector

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> Any:
        from sitl_sim.plant.disturbance import ZERO_SAMPLE, DisturbanceSample

        if not self.injector.gusts:
            return ZERO_SAMPLE
        return DisturbanceSample(force_enu_n=self.injector.gust_force_enu_n(t_s))


# -- parsing of CLI flag values (ValueError with a one-line message) -----------------------
def _floats(text: str, n: int, what: str) -> list[float]:
    parts = text.split(",")
    if len(parts) != n:
        raise ValueError(f"{what}: expected {n} comma-separated numbers, got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a list of numbers") from None
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: values must be finite")
    return vals


def parse_blackout(text: str) -> tuple[float, float]:
    """``T0:T1`` (sim seconds)."""
    a, sep, b = text.partition(":")
    if not sep:
        raise ValueError(f"--blackout: expected T0:T1, got {text!r}")
    t0, t1 = _floats(f"{a},{b}", 2, "--blackout")
    if not t0 < t1:
        raise ValueError(f"--blackout: start {t0:g} must be before end {t1:g}")
    return t0, t1


def parse_gust(text: str) -> Gust:
    """``T0:DURATION:FX,FY,FZ`` (sim seconds, seconds, ENU newtons at the peak)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"--gust: expected T0:DURATION:FX,FY,FZ, got {text!r}")
    t0, dur = _floats(f"{parts[0]},{parts[1]}", 2, "--gust")
    if dur <= 0:
        raise ValueError("--gust: duration must be > 0")
    f = _floats(parts[2], 3, "--gust force")
    return Gust(t0, dur, (f[0], f[1], f[2]))


def parse_motor(text: str) -> MotorFault:
    """``I:ETA[@T]``: motor I (0..3) at efficiency ETA (0..1) from sim time T (default 0)."""
    body, _, at = text.partition("@")
    i_text, sep, eta_text = body.partition(":")
    if not sep:
        raise ValueError(f"--motor-efficiency: expected I:ETA[@T], got {text!r}")
    try:
        i = int(i_text)
        eta = float(eta_text)
        t = float(at) if at else 0.0
    except ValueError:
        raise ValueError(f"--motor-efficiency: cannot read {text!r} as I:ETA[@T]") from None
    if not 0 <= i <= 3:
        raise ValueError(f"--motor-efficiency: motor index {i} not in 0..3")
    if not 0.0 <= eta <= 1.0:
        raise ValueError(f"--motor-efficiency: efficiency {eta:g} not in 0..1")
    return MotorFault(i, eta, t)
