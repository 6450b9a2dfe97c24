"""sitl_sim.hil.track_compare on made-up flights whose differences are known: it must find the
clock offset, a velocity scale error of the estimate, the tilt lag and the thrust."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from sitl_sim.hil.track_compare import main, report
from sitl_sim.hil.truth_log import TRUTH_COLUMNS

T0_S = 3.2168  # PX4 time of the mission's t = 0
VEL_SCALE = 0.012  # the "estimate"'s velocity reads 1.2 % high
TILT_LAG_S = 0.06  # the flown tilt follows the command this much later


def _motion(t: np.ndarray) -> dict[str, np.ndarray]:
    """A UAV swinging east-north and pitching with it (ENU/FLU), the load 0.3 m below."""
    x, vx = 0.8 * np.sin(0.9 * t), 0.72 * np.cos(0.9 * t)
    y, vy = 0.3 * np.sin(0.6 * t + 0.4), 0.18 * np.cos(0.6 * t + 0.4)
    pitch = 0.05 * np.sin(1.3 * t)  # about body y: body z tilts towards +x
    zero = np.zeros_like(t)
    return {"uav_pos_enu_m_x": x, "uav_pos_enu_m_y": y, "uav_pos_enu_m_z": 1.5 + zero,
            "uav_vel_enu_m_s_x": vx, "uav_vel_enu_m_s_y": vy, "uav_vel_enu_m_s_z": zero,
            "uav_quat_w": np.cos(pitch / 2), "uav_quat_x": zero, "uav_quat_y": np.sin(pitch / 2),
            "uav_quat_z": zero,
            "load_pos_enu_m_x": x - 0.01, "load_pos_enu_m_y": y, "load_pos_enu_m_z": 1.2 + zero,
            "load_vel_enu_m_s_x": vx, "load_vel_enu_m_s_y": vy, "load_vel_enu_m_s_z": zero}


def _write(path: Path, cols: dict[str, np.ndarray], order: list[str]) -> None:
    n = len(next(iter(cols.values())))
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(order)
        for i in range(n):
            w.writerow([cols[k][i] if isinstance(cols[k][i], str) else f"{float(cols[k][i]):.10g}"
                        for k in order])


def _flight(tmp_path: Path) -> tuple[Path, Path]:
    px4, standin = tmp_path / "px4", tmp_path / "standin"
    px4.mkdir()
    standin.mkdir()
    sim = np.arange(0.0, 20.0, 0.004)  # truth, sim time
    truth = {"t_s": sim, "px4_time_s": sim + 0.004, **_motion(sim)}
    zero = np.zeros_like(sim)
    truth.update({"uav_omega_flu_rad_s_x": zero, "uav_omega_flu_rad_s_y": zero, "uav_omega_flu_rad_s_z": zero,
                  "rotor_cmd_0": 0.41 + zero, "rotor_cmd_1": 0.39 + zero, "rotor_cmd_2": 0.40 + zero,
                  "rotor_cmd_3": 0.40 + zero, "armed": 1.0 + zero, "cable_tension_n": 1.0 + zero})
    _write(px4 / "truth.csv", truth, list(TRUTH_COLUMNS))
    t = np.arange(0.0, 8.0, 0.01)  # the companion's mission time
    state = _motion(t + T0_S - 0.004)  # the truth of that PX4 instant
    state["uav_vel_enu_m_s_x"] = state["uav_vel_enu_m_s_x"] * (1 + VEL_SCALE)
    state["uav_vel_enu_m_s_y"] = state["uav_vel_enu_m_s_y"] * (1 + VEL_SCALE)
    cmd = _motion(t + T0_S - 0.004 + TILT_LAG_S)  # what the flown tilt reaches TILT_LAG_S later
    run: dict[str, np.ndarray] = {"t_s": t, "mode": np.array(["Track"] * len(t)), **state}
    for a in "wxyz":
        run[f"cmd_quat_{a}"] = cmd[f"uav_quat_{a}"]
    for a in "xyz":
        run[f"ref_pos_enu_m_{a}"] = state[f"load_pos_enu_m_{a}"]
        run[f"ref_vel_enu_m_s_{a}"] = cmd[f"load_vel_enu_m_s_{a}"]
    run["thrust_norm"] = 0.40 + 0.0 * t
    _write(px4 / "run.csv", run, list(run))
    # the stand-in: its state is the truth, its command leads by 40 ms
    ref = dict(run)
    ref.update(_motion(t))
    cmd_ref = _motion(t + 0.04)
    for a in "wxyz":
        ref[f"cmd_quat_{a}"] = cmd_ref[f"uav_quat_{a}"]
    _write(standin / "run.csv", ref, list(ref))
    return px4, standin


def _number(pattern: str, lines: list[str]) -> list[float]:
    for line in lines:
        m = re.search(pattern, line)
        if m:
            return [float(g) for g in m.groups()]
    raise AssertionError(f"{pattern!r} not in the report:\n" + "\n".join(lines))


def test_report_finds_the_offset_the_velocity_scale_the_tilt_lag_and_the_thrust(tmp_path: Path) -> None:
    px4, standin = _flight(tmp_path)
    lines = report(px4, standin)
    (t0,) = _number(r"mission t = 0 at PX4 time ([\d.]+) s", lines)
    assert math.isclose(t0, T0_S, abs_tol=2e-4)
    (scale_x,) = _number(r"uav velocity error x = ([+-][\d.]+)·v", lines)
    (scale_y,) = _number(r"uav velocity error y = ([+-][\d.]+)·v", lines)
    assert math.isclose(scale_x, VEL_SCALE, abs_tol=5e-4)
    assert math.isclose(scale_y, VEL_SCALE, abs_tol=5e-4)
    (lag_px4,) = _number(r"PX4 \(truth\): best lag (\d+) ms", lines)
    (lag_ref,) = _number(r"stand-in: +best lag (\d+) ms", lines)
    assert lag_px4 == 1000 * TILT_LAG_S
    assert lag_ref == 40
    sent, applied = _number(r"thrust: sent ([\d.]+) normalised, PX4's mean rotor command ([\d.]+)", lines)
    assert sent == 0.4 and applied == 0.4
    (load_x,) = _number(r"uav pos_enu_m: mean \(([+-][\d.]+),", lines)
    assert abs(load_x) < 0.05  # mm: the state is the truth of its instant


def test_missing_files_are_one_line_and_exit_2(tmp_path: Path) -> None:
    assert main([str(tmp_path), str(tmp_path)]) == 2
