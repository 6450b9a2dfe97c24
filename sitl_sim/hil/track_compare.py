"""A real-PX4 flight beside the stand-in's, from their run folders: where the two part.

    python -m sitl_sim.hil.track_compare PX4_RUN_DIR STANDIN_RUN_DIR

PX4_RUN_DIR is a `track_ratio --truth` run folder (the companion's run.csv and flight.tlog, the
HIL side's truth.csv); STANDIN_RUN_DIR a `companion simulate` (or bundled `fly`) run folder,
whose state is the truth. Printed, over the Track rows:
- the PX4 time of the mission's t = 0 (the shift that best lays the companion's UAV position
  onto the truth) and what is left after it;
- the state the companion used against the truth of that instant: UAV and load position and
  velocity (mean, RMS), the UAV's tilt (body z, mrad), and a fit of the UAV velocity error to
  a·v + b·acc + c (a scale, a time shift, a bias);
- each telemetry message's own timestamp against the truth: the shift that fits best;
- the commanded tilt against the one flown (the truth on PX4, the state on the stand-in): the
  lag that fits best and the mean difference left; the normalised thrust sent against the mean
  rotor command PX4 applied;
- the load's Track error against the reference, along and across the motion, both flights.
Frames: ENU inside, as run.csv; the tlog's NED messages are turned into ENU here.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]

_Table = dict[str, np.ndarray]


def _read_csv(path: Path, numeric_skip: tuple[str, ...] = ("mode", "ref_target", "debug_json")) -> _Table:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no rows")
    out: _Table = {}
    for k in rows[0]:
        if k in numeric_skip:
            out[k] = np.array([r[k] for r in rows])
        else:
            out[k] = np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])
    return out


def _vec(t: _Table, prefix: str) -> np.ndarray:
    return np.column_stack([t[f"{prefix}_{a}"] for a in "xyz"])


def _body_z(t: _Table, prefix: str) -> np.ndarray:
    w, x, y, z = (t[f"{prefix}_{a}"] for a in "wxyz")
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def _interp(tq: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(tq, t, v[:, i]) for i in range(v.shape[1])])


def _align(run: _Table, truth: _Table, rows: np.ndarray) -> tuple[float, float]:
    """PX4 time of the mission's t = 0: best fit of the companion's UAV position to the truth."""
    tt, t = truth["px4_time_s"], run["t_s"][rows]
    est = _vec(run, "uav_pos_enu_m")[rows]
    true = _vec(truth, "uav_pos_enu_m")
    best = (np.inf, 0.0)
    coarse = np.arange(tt[0], tt[-1] - t[-1], 0.002)
    for step, grid in ((0.002, coarse), (0.0001, None)):
        if grid is None:
            grid = np.arange(best[1] - 2 * step * 20, best[1] + 2 * step * 20, step)
        for t0 in grid:
            rms = float(np.sqrt(np.mean(np.sum((_interp(t + t0, tt, true) - est) ** 2, axis=1))))
            if rms < best[0]:
                best = (rms, float(t0))
    return best[1], best[0]


def _track_error(run: _Table, rows: np.ndarray, load: np.ndarray) -> str:
    e = load - _vec(run, "ref_pos_enu_m")[rows]
    v = _vec(run, "ref_vel_enu_m_s")[rows][:, :2]
    sp = np.linalg.norm(v, axis=1)
    u = v / np.maximum(sp, 1e-9)[:, None]
    moving = sp > 0.2
    along = np.sum(e[:, :2] * u, axis=1)[moving]
    across = (u[:, 0] * e[:, 1] - u[:, 1] * e[:, 0])[moving]
    return (f"max |e| {np.max(np.linalg.norm(e, axis=1)):.4f} m, mean ({e[:, 0].mean():+.4f}, "
            f"{e[:, 1].mean():+.4f}, {e[:, 2].mean():+.4f}) m, along the motion {along.mean():+.4f} m, "
            f"across {across.mean():+.4f} m (speed > 0.2 m/s)")


def _tilt_lag(t: np.ndarray, cmd: np.ndarray, t_fly: np.ndarray, flown: np.ndarray) -> str:
    fits = []
    for lag in np.arange(0.0, 0.1201, 0.005):
        d = _interp(t + lag, t_fly, flown)[:, :2] - cmd[:, :2]
        fits.append((float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), float(lag), d.mean(axis=0)))
    rms, lag, mean = min(fits, key=lambda f: f[0])
    return (f"best lag {1000 * lag:.0f} ms (RMS {1000 * rms:.2f} mrad), mean flown - commanded there "
            f"({1000 * mean[0]:+.2f}, {1000 * mean[1]:+.2f}) mrad")


def _enu_flu_quat(q_ned_frd: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    from companion.algebra.frames import quat_ned_frd_to_enu_flu

    return quat_ned_frd_to_enu_flu(q_ned_frd)


def _tlog_stamps(tlog: Path, truth: _Table) -> list[str]:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog), dialect="common")
    series: dict[str, list[tuple[float, float, float]]] = {}
    while True:
        m = conn.recv_match()
        if m is None:
            break
        kind = m.get_type()
        if kind == "ATTITUDE_QUATERNION":
            w, x, y, z = _enu_flu_quat((m.q1, m.q2, m.q3, m.q4))
            # the tilt (body z's x, y in ENU) in the place of a position, mrad as mm below
            series.setdefault("ATTITUDE_QUATERNION", []).append(
                (m.time_boot_ms * 1e-3, 2 * (x * z + w * y), 2 * (y * z - w * x)))
        elif kind == "LOCAL_POSITION_NED":
            series.setdefault("LOCAL_POSITION_NED", []).append((m.time_boot_ms * 1e-3, m.y, m.x))
        elif kind == "ODOMETRY":
            name = "ODOMETRY (vehicle)" if m.get_srcComponent() == 1 else "ODOMETRY (load)"
            series.setdefault(name, []).append((m.time_usec * 1e-6, m.y, m.x))
    conn.close()
    sim = truth["t_s"]
    lines = []
    for name, rows in series.items():
        a = np.array(rows)
        a = a[a[:, 0] > sim[0] + 12.0]  # after the EKF origin and take-off
        if len(a) < 10:
            continue
        who = "load" if "load" in name else "uav"
        if name == "ATTITUDE_QUATERNION":
            true, unit = _body_z(truth, "uav_quat")[:, :2], "mrad of tilt"
        else:
            true, unit = _vec(truth, f"{who}_pos_enu_m")[:, :2], "mm"
        fits = []
        for delta in np.arange(-0.012, 0.01201, 0.0005):
            d = a[:, 1:3] - _interp(a[:, 0] + delta, sim, true)
            fits.append((float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), float(delta)))
        rms, delta = min(fits)
        rate = (len(a) - 1) / (a[-1, 0] - a[0, 0])
        lines.append(f"{name}: {rate:.0f} Hz; stamp T is the truth at sim time T {1000 * delta:+.1f} ms "
                     f"(RMS {1000 * rms:.2f} {unit})")
    return lines


def report(px4_dir: Path, standin_dir: Path) -> list[str]:
    run = _read_csv(px4_dir / "run.csv")
    truth = _read_csv(px4_dir / "truth.csv")
    ref = _read_csv(standin_dir / "run.csv")
    rows = run["mode"] == "Track"
    if not rows.any():
        raise ValueError(f"{px4_dir / 'run.csv'}: no Track rows")
    out = []
    t0, rms = _align(run, truth, rows)
    out.append(f"mission t = 0 at PX4 time {t0:.4f} s (UAV position RMS left {1000 * rms:.2f} mm)")
    t = run["t_s"][rows]
    tt = truth["px4_time_s"]
    out.append("companion's state - truth (Track):")
    for who in ("uav", "load"):
        for q, unit in (("pos_enu_m", "mm"), ("vel_enu_m_s", "mm/s")):
            e = _vec(run, f"{who}_{q}")[rows] - _interp(t + t0, tt, _vec(truth, f"{who}_{q}"))
            mean, rms = 1000 * e.mean(axis=0), 1000 * np.sqrt(np.mean(e * e, axis=0))
            out.append(f"  {who} {q}: mean ({mean[0]:+.2f}, {mean[1]:+.2f}, {mean[2]:+.2f}) {unit}, "
                       f"RMS ({rms[0]:.2f}, {rms[1]:.2f}, {rms[2]:.2f})")
    bz_true = _interp(t + t0, tt, _body_z(truth, "uav_quat"))
    e = _body_z(run, "uav_quat")[rows] - bz_true
    out.append(f"  uav tilt (body z, x/y): mean ({1000 * e[:, 0].mean():+.2f}, {1000 * e[:, 1].mean():+.2f}) "
               f"mrad, max |.| {1000 * np.max(np.abs(e[:, :2])):.2f} mrad")
    v_true = _interp(t + t0, tt, _vec(truth, "uav_vel_enu_m_s"))
    acc_true = np.column_stack([np.gradient(truth[f"uav_vel_enu_m_s_{a}"], tt) for a in "xy"])
    acc = _interp(t + t0, tt, acc_true)
    ev = _vec(run, "uav_vel_enu_m_s")[rows]
    for i, a in enumerate("xy"):
        design = np.column_stack([v_true[:, i], acc[:, i], np.ones(len(t))])
        sol = np.linalg.lstsq(design, ev[:, i] - v_true[:, i], rcond=None)[0]
        out.append(f"  uav velocity error {a} = {sol[0]:+.4f}·v {1000 * sol[1]:+.1f} ms·acc "
                   f"{1000 * sol[2]:+.2f} mm/s")
    out.append("telemetry stamps against the truth:")
    tlog = px4_dir / "flight.tlog"
    out.extend("  " + line for line in (_tlog_stamps(tlog, truth) if tlog.is_file() else ["no flight.tlog"]))
    out.append("commanded tilt -> flown tilt (Track):")
    cmd = _body_z(run, "cmd_quat")[rows]
    out.append("  PX4 (truth): " + _tilt_lag(t, cmd, tt - t0, _body_z(truth, "uav_quat")))
    r_rows = ref["mode"] == "Track"
    out.append("  stand-in:    " + _tilt_lag(ref["t_s"][r_rows], _body_z(ref, "cmd_quat")[r_rows], ref["t_s"],
                                             _body_z(ref, "uav_quat")))
    rotor = np.mean(np.column_stack([truth[f"rotor_cmd_{i}"] for i in range(4)]), axis=1)
    sent = run["thrust_norm"][rows] if "thrust_norm" in run else np.full(len(t), np.nan)
    out.append(f"  thrust: sent {np.nanmean(sent):.4f} normalised, PX4's mean rotor command "
               f"{np.interp(t + t0, tt, rotor).mean():.4f}")
    out.append("load Track error (truth):")
    out.append("  PX4:      " + _track_error(run, rows, _interp(t + t0, tt, _vec(truth, "load_pos_enu_m"))))
    out.append("  stand-in: " + _track_error(ref, r_rows, _vec(ref, "load_pos_enu_m")[r_rows]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_sim.hil.track_compare")
    ap.add_argument("px4_run", help="a track_ratio --truth run folder (run.csv, truth.csv, flight.tlog)")
    ap.add_argument("standin_run", help="a companion simulate run folder (run.csv)")
    args = ap.parse_args(argv)
    for d, need in ((args.px4_run, ("run.csv", "truth.csv")), (args.standin_run, ("run.csv",))):
        for f in need:
            if not (Path(d) / f).is_file():
                sys.stderr.write(f"track_compare: {d}: no {f}\n")
                return 2
    try:
        lines = report(Path(args.px4_run), Path(args.standin_run))
    except (ValueError, KeyError) as exc:
        sys.stderr.write(f"track_compare: {exc}\n")
        return 2
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
