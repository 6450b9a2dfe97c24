"""The real PX4's rate loop, sample by sample, against the stand-in's rate-loop kernel.

    python -m sitl_sim.hil.rate_trace --px4 DIR [--instance N] [--out trace.csv] [--land-mode]
    python -m sitl_sim.hil.rate_trace --trace trace.csv     # replay a recorded trace, no PX4

Records, during a 1 rad/s roll-rate step flown by a real PX4 on our physics (quiet sensors, so the
gyro PX4 receives in each HIL_SENSOR is the plant's true body rate at that step), every gyro
sample sent and every HIL_ACTUATOR_CONTROLS PX4 answers with, then feeds the same gyro sequence
and setpoint to `sitl_sim.plant._kernels.controller_step` and prints both side by side: the
torque demand each implies (the allocation inverted), per 4 ms step. Where they part is where the
stand-in's model of PX4's rate loop is wrong. After the step it lets the offboard-loss failsafe
land the vehicle and times touchdown → disarm (PX4's armed bit in HIL_ACTUATOR_CONTROLS, 250 Hz).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl_sim.hil.bridge import HilBridge
from sitl_sim.hil.sensors import NoiseConfig
from sitl_sim.hil.session import PX4_MODE_OFFBOARD, HilSession, OffboardProbe, px4_custom_mode
from sitl_sim.plant import _kernels as K
from sitl_sim.plant.inner_loop import InnerLoopGains, gain_array

__all__ = ["TraceRow", "allocated_torque", "compare", "main", "read_csv", "replay", "step_index",
           "touchdown_to_disarm"]

QUIET = NoiseConfig(accel_m_s2=0.0, gyro_rad_s=0.0, accel_bias_m_s2=0.0, gyro_bias_rad_s=0.0,
                    mag_gauss=0.0, baro_hpa=0.0, mocap_pos_m=0.0)
_K = 0.7071067811865476


@dataclass(frozen=True, slots=True)
class TraceRow:
    """One 4 ms lockstep step: the gyro sent at t_s (FLU, the true rate with quiet sensors), the
    rotor commands PX4 answered (applied from t_s), PX4's armed bit, the UAV on the ground after."""

    t_s: float
    gyro_flu_rad_s: tuple[float, float, float]
    rotor_cmd: tuple[float, float, float, float]
    armed: bool
    on_ground: bool
    z_m: float


def allocated_torque(u: Sequence[float]) -> tuple[float, float, float, float]:
    """(thrust, roll, pitch, yaw) normalised, from quad-X rotor commands (the mix inverted; exact
    where nothing saturated)."""
    return ((u[0] + u[1] + u[2] + u[3]) / 4.0, (-u[0] + u[1] + u[2] - u[3]) / (4.0 * _K),
            (-u[0] + u[1] - u[2] + u[3]) / (4.0 * _K), (-u[0] - u[1] + u[2] + u[3]) / (4.0 * _K))


class _Tracer:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.rows: list[TraceRow] = []
        self._prev: tuple[float, tuple[float, float, float]] | None = None

    def __call__(self, bridge: HilBridge) -> None:
        s = bridge.state
        if self._prev is not None:
            t, w = self._prev
            row = TraceRow(t, w, bridge.rotor_cmd, bridge.armed, s.uav_on_ground, s.uav_pos_enu_m[2])
            with self.lock:
                self.rows.append(row)
                if len(self.rows) > 60000:
                    del self.rows[:10000]
        self._prev = (s.t_s, s.uav_omega_flu_rad_s)

    def since(self, t0: float) -> list[TraceRow]:
        with self.lock:
            return [r for r in self.rows if r.t_s >= t0]


def replay(rows: Sequence[TraceRow], sp_flu: Sequence[tuple[float, float, float]], thrust: float,
           gains: InnerLoopGains, integ0: Sequence[float] = (0.0, 0.0, 0.0),
           tmax_n: float = 1.0) -> list[tuple[float, float, float, float]]:
    """The stand-in's rate kernel run on the recorded gyro samples, one call per row with
    setpoint sp_flu[i]; its rotor commands per row (0..1). integ0: its integrators at the start."""
    G = gain_array(gains)
    period = G[24] if G[24] > 0 else 0.004
    F = K.filter_coeffs(G, period)
    S = np.zeros(K.N_S)
    x = np.zeros(K.N_X)
    x[6] = 1.0
    M = np.zeros(7)
    U = np.zeros(18)
    eta = np.ones(4)
    last = np.zeros(10)
    qd = np.array([1.0, 0.0, 0.0, 0.0])
    out: list[tuple[float, float, float, float]] = []
    for i, r in enumerate(rows):
        x[10:13] = r.gyro_flu_rad_s
        sp = np.array(sp_flu[i], dtype=float)
        K.controller_step(x, period, M, U, False, qd, sp, thrust, G, S, F, tmax_n, eta, last)
        if i == 0:
            S[K.S_INT:K.S_INT + 3] = integ0
            K.controller_step(x, period, M, U, False, qd, sp, thrust, G, S, F, tmax_n, eta, last)
        out.append((float(U[1]), float(U[2]), float(U[3]), float(U[4])))
    return out


def touchdown_to_disarm(rows: Sequence[TraceRow]) -> tuple[float, float]:
    """(touchdown time, disarm time) in a trace that lands and disarms: the first step on the
    ground, the first step PX4 reports disarmed after it; ValueError if either is missing."""
    t_down = next((r.t_s for r in rows if r.on_ground and r.armed), None)
    t_off = None if t_down is None else next((r.t_s for r in rows if r.t_s >= t_down and not r.armed), None)
    if t_down is None or t_off is None:
        raise ValueError("the trace holds no touchdown followed by a disarm")
    return t_down, t_off


def _write_csv(path: str, rows: Sequence[TraceRow]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "gx", "gy", "gz", "u0", "u1", "u2", "u3", "armed", "on_ground", "z_m"])
        for r in rows:
            w.writerow([f"{r.t_s:.4f}", *(f"{v:.6f}" for v in r.gyro_flu_rad_s),
                        *(f"{v:.6f}" for v in r.rotor_cmd), int(r.armed), int(r.on_ground), f"{r.z_m:.4f}"])


def read_csv(path: str) -> list[TraceRow]:
    """A trace written by --out."""
    rows: list[TraceRow] = []
    with open(path, newline="") as fh:
        for d in csv.DictReader(fh):
            g = (float(d["gx"]), float(d["gy"]), float(d["gz"]))
            u = (float(d["u0"]), float(d["u1"]), float(d["u2"]), float(d["u3"]))
            rows.append(TraceRow(float(d["t_s"]), g, u, d["armed"] == "1", d["on_ground"] == "1",
                                 float(d["z_m"])))
    return rows


def step_index(rows: Sequence[TraceRow], gains: InnerLoopGains) -> int:
    """The row where PX4's roll torque jumps by more than half of MC_ROLLRATE_P x 1 rad/s."""
    jump = 0.5 * gains.MC_ROLLRATE_P * gains.MC_ROLLRATE_K
    return next(i for i in range(1, len(rows))
                if allocated_torque(rows[i].rotor_cmd)[1] - allocated_torque(rows[i - 1].rotor_cmd)[1] > jump)


def compare(rows: Sequence[TraceRow], gains: InnerLoopGains, n_after: int = 60
            ) -> tuple[int, list[tuple[float, float, float, float]]]:
    """Replay the 1 rad/s roll-rate step found in rows: (step row, [(t - t_step, PX4 roll torque,
    stand-in roll torque, largest |PX4 - stand-in| motor command)] from 50 rows before it to
    n_after rows after). The stand-in's integrators start at PX4's mean torque over the 25 rows
    before the step, its thrust is PX4's."""
    k = step_index(rows, gains)
    lo = max(0, k - 50)
    win = rows[lo:k + n_after]
    pre = [allocated_torque(r.rotor_cmd) for r in rows[max(0, k - 25):k]]
    thr = sum(p[0] for p in pre) / len(pre)
    integ = tuple(sum(p[j] for p in pre) / len(pre) for j in (1, 2, 3))
    sps = [(1.0, 0.0, 0.0) if lo + i >= k else (0.0, 0.0, 0.0) for i in range(len(win))]
    ours = replay(win, sps, thr, gains, integ)
    t_k = rows[k].t_s
    return k, [(r.t_s - t_k, allocated_torque(r.rotor_cmd)[1], allocated_torque(o)[1],
                max(abs(a - b) for a, b in zip(r.rotor_cmd, o, strict=True)))
               for r, o in zip(win, ours, strict=True)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_sim.hil.rate_trace")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--px4", metavar="DIR", help="fly the real PX4 in this SITL folder")
    src.add_argument("--trace", metavar="CSV", help="replay a trace written by --out instead")
    ap.add_argument("--instance", type=int, default=4, metavar="N")
    ap.add_argument("--out", default="", metavar="CSV", help="write the whole trace here")
    ap.add_argument("--land-mode", action="store_true", help="after the failsafe landing, arm again, "
                    "hover and land in Land mode (touchdown → disarm there too)")
    args = ap.parse_args(argv)
    gains = InnerLoopGains()
    landings: list[tuple[str, tuple[float, float]]] = []
    if args.trace:
        try:
            rows = read_csv(args.trace)
        except (OSError, KeyError, ValueError) as exc:
            print(f"rate_trace: {args.trace}: not a trace written by --out ({exc})", file=sys.stderr)
            return 1
    else:
        tr = _Tracer()
        try:
            with HilSession(args.px4, args.instance, noise=QUIET, on_step=tr) as session:
                probe = OffboardProbe(args.instance, session)
                try:
                    landings = _fly(probe, session, tr, args.land_mode)
                finally:
                    probe.close()
        except (TimeoutError, RuntimeError, ValueError) as exc:
            print(f"rate_trace: {exc}", file=sys.stderr)
            return 1
        finally:
            rows = tr.since(-1.0)
            if args.out:
                _write_csv(args.out, rows)
    try:
        k, cmp = compare(rows, gains)
    except (StopIteration, ZeroDivisionError):
        print("rate_trace: no 1 rad/s roll-rate step in the trace", file=sys.stderr)
        return 1
    after = [(a - b) for t, a, b, _ in cmp if t >= 0.0]
    du = max(d for t, _, _, d in cmp if t >= 0.0)
    rms = math.sqrt(sum(d * d for d in after) / len(after))
    print(f"step at t {rows[k].t_s:.3f} s; roll torque PX4 - stand-in over the {len(after)} rate-loop "
          f"samples from the step: RMS {rms:.4f}, max |.| {max(abs(d) for d in after):.4f}; "
          f"motor commands at most {du:.4f} apart")
    print("| t - t_step (ms) | PX4 roll torque | stand-in roll torque | max motor difference |")
    print("|---|---|---|---|")
    for t, a, b, d in cmp:
        if -0.013 < t < 0.1:
            print(f"| {1000 * t:.0f} | {a:+.3f} | {b:+.3f} | {d:.4f} |")
    for what, (t_down, t_off) in landings:
        print(f"{what}: touchdown at {t_down:.3f} s, disarmed at {t_off:.3f} s: {t_off - t_down:.2f} s")
    return 0


def _fly(probe: OffboardProbe, session: HilSession, tr: _Tracer, land_mode: bool
         ) -> list[tuple[str, tuple[float, float]]]:
    """Hover in OFFBOARD at 2 m, 1 s of zero rates, 0.25 s of 1 rad/s roll rate, hover again, then
    stop the setpoints (the failsafe lands the vehicle) and wait for the disarm; with land_mode
    the same once more ending in Land. The touchdown → disarm times."""
    probe.wait(lambda: probe.heartbeat is not None, 90.0, "PX4's first HEARTBEAT")

    def sane() -> bool:
        m = probe.last.get("LOCAL_POSITION_NED")
        t = session.truth().uav_pos_enu_m
        # height too: once PX4's z was ~38 m off at arming and the 2 m hover climbed to 40 m
        return m is not None and math.hypot(m.y - t[0], m.x - t[1]) < 0.5 and abs(-m.z - t[2]) < 0.5

    probe.wait(sane, 60.0, "a local position at the vehicle")
    lp = probe.last["LOCAL_POSITION_NED"]
    x0, y0 = lp.x, lp.y

    def pos() -> None:
        probe.send_position_ned(x0, y0, -2.0)

    probe.arm_in_offboard(pos)
    probe.hold(8.0, pos)
    t_h = session.truth().t_s
    probe.hold(2.0, pos)
    hov = tr.since(t_h)
    thr = sum(sum(r.rotor_cmd) / 4.0 for r in hov) / len(hov)

    def zero_rate() -> None:
        probe.send_rates_frd(0.0, 0.0, 0.0, thr)

    probe.hold(1.0, zero_rate)

    def rate() -> None:
        probe.send_rates_frd(1.0, 0.0, 0.0, thr)

    probe.hold(0.25, rate)
    probe.hold(4.0, pos)
    landings: list[tuple[str, tuple[float, float]]] = []
    t_loss = session.truth().t_s
    probe.wait(lambda: not session.bridge.armed, 40.0, "PX4 to disarm after the failsafe landing")
    landings.append(("offboard-loss failsafe descent", touchdown_to_disarm(tr.since(t_loss))))
    if land_mode:
        probe.hold(2.0)
        probe.set_mode(PX4_MODE_OFFBOARD)
        probe.arm_in_offboard(pos)
        probe.hold(6.0, pos)
        t_land = session.truth().t_s
        land = px4_custom_mode(4, 6)  # AUTO.LAND

        def ask_land() -> None:
            pos()
            if probe.custom_mode != land:
                probe.set_mode(land)

        probe.wait(lambda: not session.bridge.armed, 40.0, "PX4 to disarm after Land", ask_land)
        landings.append(("Land mode", touchdown_to_disarm(tr.since(t_land))))
    return landings


if __name__ == "__main__":
    sys.exit(main())
