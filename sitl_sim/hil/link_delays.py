"""How old what the companion sees of PX4 is, and how soon PX4 flies what it is sent.

    python -m sitl_sim.hil.link_delays --px4 DIR [--instance 7]

On our physics (HilSession, mocap, real time), hovering in OFFBOARD at 2 m:
1. estimator: 4 s at 1 m/s east, 0.5 m/s north (velocity setpoints); each LOCAL_POSITION_NED
   (asked at 100 Hz) against the true position at its own timestamp shifted by d, RMS per d — the
   d of the smallest RMS is the estimate's delay; and how old it is when it reaches us (sim time);
2. setpoints: 40 SET_ATTITUDE_TARGETs (±0.5° roll in turn, the hover thrust), each timed from the
   sim time at sending to PX4's own ATTITUDE_TARGET that shows it (its timestamp, and its arrival
   back at us).
PX4's clock is HIL_SENSOR.time_usec = 4000 µs + sim time (sitl_sim.hil.bridge). Prints the figures.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from typing import Any

import numpy as np

from sitl_sim.hil.bridge import HilBridge
from sitl_sim.hil.fidelity import START_RADIUS_M, quat_ned, same_quat
from sitl_sim.hil.session import HilSession, OffboardProbe

__all__ = ["main"]

PX4_CLOCK_OFFSET_S = 0.004
VEL_ONLY_MASK = 0b1001_1100_0111  # SET_POSITION_TARGET_LOCAL_NED: velocity + yaw


class _Truth:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.t: list[float] = []
        self.north: list[float] = []
        self.east: list[float] = []

    def __call__(self, bridge: HilBridge) -> None:
        s = bridge.state
        with self.lock:
            self.t.append(s.t_s)
            self.east.append(s.uav_pos_enu_m[0])
            self.north.append(s.uav_pos_enu_m[1])



def _hover(probe: OffboardProbe, session: HilSession) -> Any:
    probe.wait(lambda: probe.heartbeat is not None, 90.0, "PX4's first HEARTBEAT")
    probe.set_interval(32, 100.0)  # LOCAL_POSITION_NED
    probe.set_interval(83, 100.0)  # ATTITUDE_TARGET

    def at_vehicle() -> bool:  # not PX4's pre-origin first position (docs/px4_fidelity.md)
        m = probe.last.get("LOCAL_POSITION_NED")
        t = session.truth().uav_pos_enu_m
        return m is not None and math.hypot(m.y - t[0], m.x - t[1]) < START_RADIUS_M

    probe.wait(at_vehicle, 60.0, "a local position at the vehicle")
    lp = probe.last["LOCAL_POSITION_NED"]

    def pos() -> None:
        probe.send_position_ned(lp.x, lp.y, -2.0)

    probe.arm_in_offboard(pos)
    probe.hold(6.0, pos)
    return pos


def _estimator(probe: OffboardProbe, session: HilSession, truth: _Truth) -> None:
    samples: list[tuple[float, float, float, float]] = []  # PX4 time, north, east, sim time at us

    def vel() -> None:
        probe.conn.mav.set_position_target_local_ned_send(0, probe.target_system, 1, 1, VEL_ONLY_MASK,
                                                          0, 0, 0, 0.5, 1.0, 0, 0, 0, 0, 0, 0)

    def collect() -> bool:
        m = probe.last.pop("LOCAL_POSITION_NED", None)
        if m is not None:
            samples.append((m.time_boot_ms * 1e-3 - PX4_CLOCK_OFFSET_S, m.x, m.y, session.truth().t_s))
        return False

    t_end = time.monotonic() + 4.0
    probe.wait(lambda: collect() or time.monotonic() > t_end, 10.0, "flying 1.1 m/s", vel)
    s = np.array(samples[len(samples) // 3:])  # at speed
    with truth.lock:
        th, tn, te = np.array(truth.t), np.array(truth.north), np.array(truth.east)
    rms = {}
    for d_ms in range(-12, 44, 4):
        n = np.interp(s[:, 0] - d_ms * 1e-3, th, tn)
        e = np.interp(s[:, 0] - d_ms * 1e-3, th, te)
        rms[d_ms] = float(np.sqrt(np.mean((s[:, 1] - n) ** 2 + (s[:, 2] - e) ** 2)))
    best = min(rms, key=lambda k: rms[k])
    age = s[:, 3] - s[:, 0]
    print(f"estimator: LOCAL_POSITION_NED matches the truth best {best} ms before its timestamp "
          f"(RMS {1000 * rms[best]:.1f} mm; at 0 ms {1000 * rms[0]:.1f} mm, at 20 ms "
          f"{1000 * rms[20]:.1f} mm), {len(s)} samples; age on arrival (sim) mean "
          f"{1000 * age.mean():.1f} ms, max {1000 * age.max():.1f} ms")


def _setpoint_echo(probe: OffboardProbe, session: HilSession, thrust: float) -> None:
    yaw = math.pi / 2
    probe.hold(1.5, lambda: probe.send_attitude(0.0, 0.0, yaw, thrust))
    taken: list[float] = []
    back: list[float] = []
    for k in range(40):
        roll = math.radians(0.5 if k % 2 else -0.5)
        q = quat_ned(roll, 0.0, yaw)
        probe.last.pop("ATTITUDE_TARGET", None)
        t_send = session.truth().t_s
        got: dict[str, float] = {}

        def seen(q: tuple[float, float, float, float] = q, t_send: float = t_send,
                 got: dict[str, float] = got) -> bool:
            m = probe.last.get("ATTITUDE_TARGET")
            if m is None or got:
                return bool(got)
            t_px4 = m.time_boot_ms * 1e-3 - PX4_CLOCK_OFFSET_S
            if t_px4 > t_send - 5e-4 and same_quat(m.q, q):
                got["px4"], got["back"] = t_px4, session.truth().t_s
            return bool(got)

        def send(roll: float = roll) -> None:
            probe.send_attitude(roll, 0.0, yaw, thrust)

        try:
            probe.wait(seen, 1.0, "PX4's ATTITUDE_TARGET", send)
        except TimeoutError:
            continue
        taken.append(got["px4"] - t_send)
        back.append(got["back"] - t_send)
        probe.hold(0.05, send)
    a, b = np.array(taken) * 1000, np.array(back) * 1000
    print(f"setpoints: PX4 flies a new SET_ATTITUDE_TARGET {np.median(a):.1f} ms "
          f"(p90 {np.percentile(a, 90):.1f}) after it was sent (sim time); its ATTITUDE_TARGET is back "
          f"at us after {np.median(b):.1f} ms "
          f"(p90 {np.percentile(b, 90):.1f}); {len(a)} of 40 seen")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_sim.hil.link_delays")
    ap.add_argument("--px4", required=True, metavar="DIR", help="PX4 SITL folder")
    ap.add_argument("--instance", type=int, default=7, metavar="N")
    args = ap.parse_args(argv)
    truth = _Truth()
    try:
        with HilSession(args.px4, args.instance, on_step=truth) as session:
            probe = OffboardProbe(args.instance, session)
            try:
                pos = _hover(probe, session)
                _estimator(probe, session, truth)
                probe.hold(4.0, pos)
                _setpoint_echo(probe, session, 0.40)
            finally:
                probe.close()
    except (TimeoutError, RuntimeError, ValueError) as exc:
        print(f"link_delays: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
