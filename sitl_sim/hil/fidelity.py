"""Fidelity of the stand-in's inner loop against the real PX4's, on identical physics.

    python -m sitl_sim.hil.fidelity --px4 DIR [--instance N]

Both fly the plant of `config/vehicles/paper_table1.yaml` (load hanging) with the same tune (the
vehicle file's `px4_params:` = the stand-in's InnerLoopGains). The stand-in's figures come from
`sitl_sim.plant.step_response` (hover with the load at rest, steps commanded on the inner loop);
the real PX4's from offboard setpoints sent to it while it hovers on `sitl_sim.hil` (attitude
10 deg roll and pitch steps from the present attitude at the measured hover thrust, a 1 rad/s
roll-rate step, the hover thrust it settles at, the time from the last offboard setpoint to
its failsafe mode change, seen in its HEARTBEAT, and, that failsafe's descent left to land, the
time from touchdown to PX4's disarm). PX4 keeps flying its position controller's
attitude for up to ~0.6 s after the first SET_ATTITUDE_TARGET, so each step starts only once PX4
flies our kind of setpoint (its own ATTITUDE_TARGET shows our attitude; for rates, 1 s of zero rates).
Metrics on the true state: 10 → 90 % rise time and overshoot of the step. "Differ" means more
than 20 % apart, or for overshoots (themselves fractions) more than 5 points. Prints a Markdown
table (docs/px4_fidelity.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from sitl_sim.hil.bridge import HilBridge
from sitl_sim.hil.session import PX4_MODE_OFFBOARD, HilSession, OffboardProbe
from sitl_sim.plant.inner_loop import InnerLoopGains, ThrustCurve
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.step_response import attitude_step_response, rate_step_response
from sitl_sim.px4.commander import commander_param_specs

__all__ = ["Sample", "loss_window", "main", "quat_ned", "same_quat", "step_metrics", "touchdown_to_disarm"]

START_RADIUS_M = 0.5  # PX4's local position must be this close to the truth before the hover


@dataclass(frozen=True, slots=True)
class Sample:
    t_s: float
    rpy_rad: tuple[float, float, float]  # FRD-style roll/pitch/yaw of the body (roll right +, nose up +)
    rates_frd_rad_s: tuple[float, float, float]
    rotor_mean: float
    on_ground: bool  # the UAV, after this step
    armed: bool  # PX4's armed bit in the HIL_ACTUATOR_CONTROLS applied in this step


def _rpy_frd(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Roll (right wing down +), pitch (nose up +), yaw of an ENU/FLU attitude quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, -pitch, -yaw  # FLU pitch/yaw → FRD sense


def step_metrics(t: list[float], y: list[float], step: float) -> tuple[float, float]:
    """(10 → 90 % rise time, overshoot fraction) of y (already minus its initial value)."""
    v = [yi / step for yi in y]
    t10 = next((ti for ti, vi in zip(t, v, strict=True) if vi >= 0.1), math.inf)
    t90 = next((ti for ti, vi in zip(t, v, strict=True) if vi >= 0.9), math.inf)
    return t90 - t10, max(0.0, max(v) - 1.0)


class _Recorder:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[Sample] = []

    def __call__(self, bridge: HilBridge) -> None:
        s = bridge.state
        p, q, r = s.uav_omega_flu_rad_s
        smp = Sample(s.t_s, _rpy_frd(s.uav_quat_wxyz), (p, -q, -r), sum(bridge.rotor_cmd) / 4.0,
                     s.uav_on_ground, bridge.armed)
        with self.lock:
            self.samples.append(smp)
            if len(self.samples) > 20000:
                del self.samples[:5000]

    def since(self, t0: float) -> list[Sample]:
        with self.lock:
            return [s for s in self.samples if s.t_s >= t0]


def quat_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """FRD→NED quaternion of roll/pitch/yaw (ZYX), as OffboardProbe.send_attitude builds it."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def same_quat(a: Sequence[float], b: Sequence[float]) -> bool:
    return abs(sum(x * y for x, y in zip(a, b, strict=True))) > 1.0 - 1e-5


def _switch_setpoint_kind(probe: OffboardProbe, session: HilSession, send: Callable[[], None],
                          taken: Callable[[Any], bool], what: str) -> None:
    """Stream `send` until three ATTITUDE_TARGETs in a row satisfy `taken` (bounded), then 0.1 s more."""
    seen: list[Any] = []

    def ours() -> bool:
        m = probe.last.get("ATTITUDE_TARGET")
        if m is not None and (not seen or m is not seen[-1]):
            seen.append(m)
        return len(seen) >= 3 and all(taken(x) for x in seen[-3:])

    probe.wait(ours, 10.0, what, send)
    probe.hold(0.1, send)



def loss_window(t_last_s: float, beats: Sequence[tuple[float, int]]) -> tuple[float, float]:
    """(earliest, latest) time after the last setpoint (t_last_s) at which the mode left OFFBOARD,
    from the heartbeats seen, (time, custom_mode) in order: between the last one still in OFFBOARD
    (or t_last_s) and the first one out of it after t_last_s."""
    t_out = next(t for t, m in beats if t >= t_last_s and m != PX4_MODE_OFFBOARD)
    t_in = max((t for t, m in beats if t_last_s <= t < t_out and m == PX4_MODE_OFFBOARD), default=t_last_s)
    return t_in - t_last_s, t_out - t_last_s


def _failsafe_window(probe: OffboardProbe, session: HilSession, pos: Callable[[], None],
                     phases: Sequence[float] = (0.05, 0.3, 0.55, 0.8)) -> tuple[float, float, int]:
    """When PX4 leaves OFFBOARD after the last setpoint: (earliest, latest, its custom_mode).

    PX4 shows its mode only in HEARTBEAT, 1 Hz on this link (it ignores SET_MESSAGE_INTERVAL for
    it), so one loss is timed only to the second. Each trial stops the setpoints at another phase
    of the heartbeat (0.05, 0.3, 0.55, 0.8 s after one) and gives the window between the last
    heartbeat still in OFFBOARD and the first one out of it; the trials' windows intersect.
    """
    lo, hi, mode = 0.0, math.inf, 0
    for phase in phases:
        deadline = time.monotonic() + 30.0
        while probe.custom_mode != PX4_MODE_OFFBOARD:  # back to OFFBOARD after the last trial
            if time.monotonic() > deadline:
                raise TimeoutError("PX4 did not return to OFFBOARD between failsafe trials")
            probe.hold(1.2, pos)
            probe.set_mode(PX4_MODE_OFFBOARD)
        probe.hold(3.0, pos)
        hb0 = probe.heartbeat

        def new_beat(hb0: Any = hb0) -> bool:
            return probe.heartbeat is not hb0

        probe.wait(new_beat, 5.0, "a heartbeat", pos)
        t_stop = session.truth().t_s + phase
        sent: list[float] = []

        def pos_until(t_stop: float = t_stop, sent: list[float] = sent) -> None:
            if session.truth().t_s < t_stop:
                pos()
                sent.append(session.truth().t_s)

        beats: list[tuple[float, int]] = []
        seen: list[Any] = []

        def out_of_offboard(beats: list[tuple[float, int]] = beats, seen: list[Any] = seen) -> bool:
            hb = probe.heartbeat
            if hb is not None and (not seen or hb is not seen[-1]):
                seen.append(hb)
                beats.append((session.truth().t_s, int(hb.custom_mode)))
            return probe.custom_mode != PX4_MODE_OFFBOARD

        probe.wait(out_of_offboard, 20.0, "PX4's offboard-loss failsafe", pos_until)
        a, b = loss_window(sent[-1], beats)
        lo, hi = max(lo, a), min(hi, b)
        mode = int(probe.custom_mode or 0)
    return lo, hi, mode


def measure_px4(px4_dir: str, instance: int) -> dict[str, float]:
    rec = _Recorder()
    out: dict[str, float] = {}
    with HilSession(px4_dir, instance, on_step=rec) as session:
        probe = OffboardProbe(instance, session)
        try:
            probe.wait(lambda: probe.heartbeat is not None, 90.0, "PX4's first HEARTBEAT")
            probe.set_interval(32, 30.0)
            probe.set_interval(83, 50.0)  # ATTITUDE_TARGET: which setpoint PX4 is flying
            # PX4's first LOCAL_POSITION_NED comes before its EKF origin is set (seen: x, y of
            # -5.2e6, -1.1e6 m); hovering "there" flew the vehicle at MPC_XY_VEL_MAX for the whole
            # run. Take a position within START_RADIUS_M of the truth (mocap: the same frame)
            def sane() -> bool:
                m = probe.last.get("LOCAL_POSITION_NED")
                t = session.truth().uav_pos_enu_m
                # and its height: once (18 Dec, instance 4) PX4's z was ~38 m off the truth at
                # arming and the "2 m hover" climbed to 40 m
                return (m is not None and math.hypot(m.y - t[0], m.x - t[1]) < START_RADIUS_M
                        and abs(-m.z - t[2]) < START_RADIUS_M)

            probe.wait(sane, 60.0, "a local position at the vehicle")
            lp = probe.last["LOCAL_POSITION_NED"]
            x0, y0, z0 = lp.x, lp.y, -2.0

            def pos() -> None:
                probe.send_position_ned(x0, y0, z0)

            probe.arm_in_offboard(pos)
            probe.hold(8.0, pos)
            t_h = session.truth().t_s
            probe.hold(3.0, pos)
            hover = [s.rotor_mean for s in rec.since(t_h)]
            thr = sum(hover) / len(hover)
            out["hover_thrust"] = thr
            for axis, idx in (("roll", 0), ("pitch", 1)):
                step = math.radians(10.0)
                roll0, pitch0, yaw0 = rec.since(session.truth().t_s - 0.1)[0].rpy_rad
                yaw_ned = math.pi / 2 + yaw0  # hold the heading
                q_hold = quat_ned(roll0, pitch0, yaw_ned)

                def hold_att(r: float = roll0, p: float = pitch0, y: float = yaw_ned) -> None:
                    probe.send_attitude(r, p, y, thr)

                # PX4 flies its position controller's attitude for up to ~0.6 s after the first
                # SET_ATTITUDE_TARGET (until the commander switches the control mode): hold the
                # present attitude until PX4's own ATTITUDE_TARGET is ours, then step from there
                def taken(m: Any, q: tuple[float, float, float, float] = q_hold) -> bool:
                    return same_quat(m.q, q) and abs(m.thrust - thr) < 1e-6

                _switch_setpoint_kind(probe, session, hold_att, taken, "PX4 to fly our attitude setpoint")
                base = rec.since(session.truth().t_s - 0.02)[0].rpy_rad[idx]
                t0 = session.truth().t_s

                def att(axis: str = axis, r: float = roll0, p: float = pitch0, y: float = yaw_ned,
                        step: float = step) -> None:
                    dr, dp = (step, 0.0) if axis == "roll" else (0.0, step)
                    probe.send_attitude(r + dr, p + dp, y, thr)

                probe.hold(0.6, att)
                ss = rec.since(t0)
                out[f"{axis}_rise_s"], out[f"{axis}_overshoot"] = step_metrics(
                    [s.t_s - t0 for s in ss], [s.rpy_rad[idx] - base for s in ss], step)
                probe.hold(5.0, pos)

            def zero_rate() -> None:
                probe.send_rates_frd(0.0, 0.0, 0.0, thr)

            # the same switch for body rates: zero rates first. PX4 streams no ATTITUDE_TARGET
            # while it flies rates (no attitude setpoint), so hold them for 1 s, above the ~0.6 s
            # the attitude switch took
            probe.hold(1.0, zero_rate)
            t0 = session.truth().t_s
            base_rate = rec.since(t0 - 0.02)[0].rates_frd_rad_s[0]

            def rate() -> None:
                probe.send_rates_frd(1.0, 0.0, 0.0, thr)

            probe.hold(0.25, rate)
            ss = rec.since(t0)
            out["rate_rise_s"], out["rate_overshoot"] = step_metrics(
                [s.t_s - t0 for s in ss], [s.rates_frd_rad_s[0] - base_rate for s in ss], 1.0 - base_rate)
            out["rate_peak"] = max(s.rates_frd_rad_s[0] for s in ss)
            probe.hold(5.0, pos)
            lo, hi, mode = _failsafe_window(probe, session, pos)
            out["failsafe_lo_s"], out["failsafe_hi_s"] = lo, hi
            out["failsafe_s"] = 0.5 * (lo + hi)
            out["failsafe_mode"] = float(mode)
            # the last trial's failsafe descent, left to land: touchdown -> PX4 disarmed (its armed
            # bit in HIL_ACTUATOR_CONTROLS, every 4 ms)
            t_fs = session.truth().t_s
            probe.wait(lambda: not session.bridge.armed, 40.0, "PX4 to land and disarm after the failsafe")
            out["disarm_after_touchdown_s"] = touchdown_to_disarm(rec.since(t_fs))
        finally:
            probe.close()
    return out


def touchdown_to_disarm(samples: Sequence[Sample]) -> float:
    """Time from the first step with the UAV on the ground (armed) to the first one disarmed;
    ValueError if the samples hold no touchdown or no disarm after it."""
    t_down = next((s.t_s for s in samples if s.on_ground and s.armed), None)
    if t_down is None:
        raise ValueError("PX4 disarmed, but the UAV never touched the ground armed")
    t_off = next((s.t_s for s in samples if s.t_s >= t_down and not s.armed), None)
    if t_off is None:
        raise ValueError("PX4 did not disarm after the touchdown")
    return t_off - t_down


def measure_standin() -> dict[str, float]:
    v = load_vehicle()
    g = InnerLoopGains()
    r = attitude_step_response(v, "roll", gains=g)
    p = attitude_step_response(v, "pitch", gains=g)
    w = rate_step_response(v, "roll", gains=g)
    specs = commander_param_specs(0.5)
    return {
        "hover_thrust": ThrustCurve(v).hover_thrust_norm_with_load(v.m_l_kg),
        "roll_rise_s": r.rise_time_s, "roll_overshoot": r.overshoot_frac,
        "pitch_rise_s": p.rise_time_s, "pitch_overshoot": p.overshoot_frac,
        "rate_rise_s": w.rise_time_s, "rate_overshoot": w.overshoot_frac, "rate_peak": 1.0 + w.overshoot_frac,
        # by construction: the stand-in's commander leaves OFFBOARD (for Position) once its
        # COM_OF_LOSS_T has elapsed since the last setpoint
        "failsafe_s": specs["COM_OF_LOSS_T"].default,
        # by construction too: its land detector declares "landed" SIM_LAND_DET_T after the
        # touchdown, and it disarms COM_DISARM_LAND after that
        "disarm_after_touchdown_s": specs["SIM_LAND_DET_T"].default + specs["COM_DISARM_LAND"].default,
    }


_ROWS = (
    ("hover thrust (normalised, load hanging)", "hover_thrust", "{:.3f}"),
    ("roll 10 deg step: 10-90 % rise (s)", "roll_rise_s", "{:.3f}"),
    ("roll 10 deg step: overshoot", "roll_overshoot", "{:.1%}"),
    ("pitch 10 deg step: 10-90 % rise (s)", "pitch_rise_s", "{:.3f}"),
    ("pitch 10 deg step: overshoot", "pitch_overshoot", "{:.1%}"),
    ("roll rate 1 rad/s step: 10-90 % rise (s)", "rate_rise_s", "{:.3f}"),
    ("roll rate 1 rad/s step: overshoot", "rate_overshoot", "{:.1%}"),
    ("roll rate 1 rad/s step: peak rate in 0.25 s (rad/s)", "rate_peak", "{:.2f}"),
    ("offboard loss → failsafe mode (s, sim time)", "failsafe_s", "{:.2f}"),
    ("failsafe descent: touchdown → disarmed (s, sim time)", "disarm_after_touchdown_s", "{:.2f}"),
)


def table(standin: dict[str, float], px4: dict[str, float]) -> str:
    lines = ["| quantity | stand-in | real PX4 | differ > 20 %? |", "|---|---|---|---|"]
    for label, key, fmt in _ROWS:
        a, b = standin[key], px4[key]
        if key.endswith("overshoot"):  # a fraction itself: compare in points (5 % of the step)
            big = not abs(b - a) <= 0.05
        else:
            big = not abs(b - a) <= 0.2 * abs(a)
        lines.append(f"| {label} | {fmt.format(a)} | {fmt.format(b)} | {'**yes**' if big else 'no'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_sim.hil.fidelity")
    ap.add_argument("--px4", required=True, metavar="DIR", help="PX4 SITL folder")
    ap.add_argument("--instance", type=int, default=4, metavar="N")
    args = ap.parse_args(argv)
    standin = measure_standin()
    try:
        px4 = measure_px4(args.px4, args.instance)
    except (TimeoutError, RuntimeError, ValueError) as exc:
        print(f"fidelity: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # PX4 and the bridge are already stopped by the session's exit
        print("fidelity: interrupted", file=sys.stderr)
        return 130
    print(table(standin, px4))
    mode = int(px4["failsafe_mode"])
    lo, hi = px4["failsafe_lo_s"], px4["failsafe_hi_s"]
    print(f"\nPX4's offboard-loss failsafe: between {lo:.2f} and {hi:.2f} s "
          f"after the last setpoint (the row gives the middle), to main mode {(mode >> 16) & 0xFF} "
          f"sub {(mode >> 24) & 0xFF}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
