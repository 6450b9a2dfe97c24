"""Benchmark of the simulator core: physics steps per second and real-time factor.

    python benchmarks/bench_physics.py [--seconds S] [--dt DT]

Cases (all at the physics step dt, default 1 ms, simulated time S, default 5 s):
  physics, taut hover, rotors       Plant.step_rotors one step at a time (as a shell drives it)
  physics, taut hover, rotors x1000 Plant.step_rotors(cmd, n_steps=1000)
  physics, swinging, wrench         Plant.step_wrench, large taut swing
  physics + inner loop (attitude)   InnerLoopSim.step_attitude, one step per call
  physics + inner loop (rates)      InnerLoopSim.step_rates, one step per call
  ... the same with a white-noise disturbance (sampled in Python every step)
  Plant.state read alone                 cost of one state snapshot (not a physics step)
Also prints the inner loop's measured step responses, tuned defaults and PX4 stock gains (the
figures in docs/physics.md).
Real-time factor = simulated seconds / wall seconds; the target is >= 100 at 1 kHz.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

from sitl_sim.plant.disturbance import WhiteNoiseDisturbance
from sitl_sim.plant.inner_loop import PX4_STOCK_GAINS, InnerLoopGains, InnerLoopSim
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.physics import Plant
from sitl_sim.plant.step_response import attitude_step_response, rate_step_response


def _hover(p, dt: float) -> Plant:  # type: ignore[no-untyped-def]
    # the vehicle comes in already loaded: reading its YAML (~10 ms) inside a timed case was most
    # of the 1000-steps-a-call figure (3.0 us a step reported against 0.8 us)
    plant = Plant(p, dt)
    per = p.m_total_kg * p.g_m_s2 / 4
    plant.set_state(uav_pos_enu_m=(0, 0, 5.3), load_pos_enu_m=(0, 0, 5.0), rotor_thrust_n=(per,) * 4)
    return plant


def _time(fn: Callable[[], None], n_steps: int, dt: float) -> tuple[float, float]:
    t0 = time.perf_counter()
    fn()
    wall = time.perf_counter() - t0
    return n_steps / wall, n_steps * dt / wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per case (default 5)")
    ap.add_argument("--dt", type=float, default=0.001, help="physics step in s (default 0.001)")
    args = ap.parse_args(argv)
    dt = args.dt
    n = round(args.seconds / dt)
    p = load_vehicle()
    u = p.m_total_kg * p.g_m_s2 / 4 / p.max_thrust_per_rotor_n
    cmd = (u, u, u, u)
    hover_norm = p.m_total_kg * p.g_m_s2 / p.max_total_thrust_n

    def rotors_single() -> None:
        plant = _hover(p, dt)
        step = plant.step_rotors
        for _ in range(n):
            step(cmd)

    def rotors_batch() -> None:
        plant = _hover(p, dt)
        for _ in range(n // 1000):
            plant.step_rotors(cmd, 1000)

    def swinging() -> None:
        plant = Plant(p, dt)
        th = 0.8
        plant.set_state(uav_pos_enu_m=(0.3 * math.sin(th), 0, 5 + 0.3 * math.cos(th)),
                        load_pos_enu_m=(0, 0, 5))
        for _ in range(n):
            plant.step_wrench(p.m_total_kg * p.g_m_s2, (0.0, 0.0, 0.0))

    def inner_attitude() -> None:
        loop = InnerLoopSim(_hover(p, dt))
        a = math.radians(5)
        q = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
        for k in range(n):
            loop.step_attitude(q if (k // 500) % 2 else (1.0, 0.0, 0.0, 0.0), hover_norm, dt)

    def inner_rates() -> None:
        loop = InnerLoopSim(_hover(p, dt))
        for k in range(n):
            loop.step_rates((0.2 if (k // 200) % 2 else -0.2, 0.0, 0.0), hover_norm, dt)

    def inner_attitude_noise() -> None:
        plant = _hover(p, dt)
        plant.set_disturbance(WhiteNoiseDisturbance((0.2, 0.2, 0.2), (0.002, 0.002, 0.002)))
        loop = InnerLoopSim(plant)
        for _ in range(n):
            loop.step_attitude((1.0, 0.0, 0.0, 0.0), hover_norm, dt)

    def state_reads() -> None:
        plant = _hover(p, dt)
        for _ in range(n):
            _ = plant.state

    cases = [
        ("physics, taut hover, rotors (1 step/call)", rotors_single),
        ("physics, taut hover, rotors (1000 steps/call)", rotors_batch),
        ("physics, taut swinging, wrench (1 step/call)", swinging),
        ("physics + inner loop, attitude (1 step/call)", inner_attitude),
        ("physics + inner loop, rates (1 step/call)", inner_rates),
        ("physics + inner loop, attitude, white-noise disturbance", inner_attitude_noise),
        ("Plant.state read alone (per call)", state_reads),
    ]
    from sitl_sim.plant import _kernels
    t0 = time.perf_counter()
    warm = InnerLoopSim(_hover(p, dt))
    warm.step_attitude((1.0, 0.0, 0.0, 0.0), hover_norm, 10 * dt)
    warm.step_rates((0.0, 0.0, 0.0), hover_norm, 10 * dt)
    warm.plant.step_wrench(1.0, (0.0, 0.0, 0.0), 10)
    warm_s = time.perf_counter() - t0
    print(f"dt = {dt * 1e3:g} ms, {args.seconds:g} s simulated per case, Python {sys.version.split()[0]}, "
          f"numba JIT {'on' if _kernels.JIT else 'off'} (first use incl. compile/cache load: {warm_s:.2f} s)")
    print(f"{'case':56s} {'steps/s':>10s} {'us/step':>8s} {'x real time':>12s}")
    for name, fn in cases:
        rate, rtf = _time(fn, n, dt)
        print(f"{name:56s} {rate:10.0f} {1e6 / rate:8.1f} {rtf:12.1f}")
    print()
    for label, gains in (("tuned defaults, InnerLoopGains()", InnerLoopGains()),
                         ("PX4 stock gains, PX4_STOCK_GAINS", PX4_STOCK_GAINS)):
        print(f"inner-loop step responses (hover, load hanging, {label}):")
        for axis, step in (("roll", 10.0), ("pitch", 10.0), ("yaw", 30.0)):
            r = attitude_step_response(p, axis, math.radians(step), gains)
            print(f"  attitude {axis:5s} {step:4.0f} deg: rise(10-90%) {r.rise_time_s * 1e3:5.0f} ms, "
                  f"overshoot {r.overshoot_frac * 100:4.1f} %, "
                  f"settling(5%) {r.settling_time_s * 1e3:5.0f} ms")
        for axis in ("roll", "pitch", "yaw"):
            r = rate_step_response(p, axis, 1.0, gains)
            print(f"  rate     {axis:5s} 1 rad/s: rise(10-90%) {r.rise_time_s * 1e3:5.0f} ms, overshoot "
                  f"{r.overshoot_frac * 100:4.1f} %, error at 0.5 s {r.final_error_frac * 100:4.1f} %")
    print()
    print("integration error, taut swinging 10 s (theta0 = 0.8 rad, f = 1.1 m g, no drag), vs dt = 0.125 ms:")
    ref = _swing_final(p, 0.000125)
    for h in (0.004, 0.002, 0.001, 0.0005):
        fin, resid = _swing_final(p, h)
        err = max(math.dist(fin[0], ref[0][0]), math.dist(fin[1], ref[0][1]))
        print(f"  dt {h * 1e3:5.3f} ms: position error {err:.2e} m, "
              f"|E(T) - E(0) - thrust work| {resid:.2e} J")
    return 0


def _swing_final(p, h: float) -> tuple[tuple, float]:  # type: ignore[no-untyped-def]
    plant = Plant(p, h)
    th = 0.8
    m = p.m_total_kg
    n = (math.sin(th), 0.0, math.cos(th))
    c = (0.0, 0.0, 5.0)
    lv, ll = p.m_l_kg / m * p.cable_length_m, p.m_v_kg / m * p.cable_length_m
    plant.set_state(uav_pos_enu_m=tuple(ci + lv * ni for ci, ni in zip(c, n)),
                    load_pos_enu_m=tuple(ci - ll * ni for ci, ni in zip(c, n)),
                    uav_vel_enu_m_s=(0.3, 0.4, 0.0), load_vel_enu_m_s=(0.3, -1.0, 0.0))

    def energy() -> float:
        s = plant.state
        return (0.5 * p.m_v_kg * sum(v * v for v in s.uav_vel_enu_m_s)
                + 0.5 * p.m_l_kg * sum(v * v for v in s.load_vel_enu_m_s)
                + p.g_m_s2 * (p.m_v_kg * s.uav_pos_enu_m[2] + p.m_l_kg * s.load_pos_enu_m[2]))

    e0, z0 = energy(), plant.state.uav_pos_enu_m[2]
    f = 1.1 * m * p.g_m_s2
    plant.step_wrench(f, (0.0, 0.0, 0.0), round(10.0 / h))
    s = plant.state
    return (s.uav_pos_enu_m, s.load_pos_enu_m), abs(energy() - e0 - f * (s.uav_pos_enu_m[2] - z0))


if __name__ == "__main__":
    sys.exit(main())
