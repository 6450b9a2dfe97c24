"""Per-run metrics over the Track phase: completed, L2 norm of the load position error
(sqrt(∫|e|² dt), m·s^0.5), max and RMS error, velocity smoothness (RMS jerk of the load and of
the UAV velocity: second differences of the velocity at the control rate, m/s³), and the series
the study averages over time. Pure."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.logs.columns import RunColumns

METRICS = ("l2_err_m_s05", "err_max_m", "err_rms_m", "load_rms_jerk_m_s3", "uav_rms_jerk_m_s3")


def _track_arrays(rows: Sequence[dict[str, Any]] | RunColumns) -> dict[str, np.ndarray]:
    """The Track rows' time, load position error (load − reference position, whatever the
    reference's target), load, UAV and reference velocities."""
    if isinstance(rows, RunColumns):
        mask = np.array([m.lower() == "track" for m in rows.modes], dtype=bool)
        if not mask.any():
            return {}

        def col(k: str) -> np.ndarray:
            return np.array(rows.column(k)[mask])

        t = col("t_s")
        e = np.stack([col(f"load_pos_enu_m_{c}") - col(f"ref_pos_enu_m_{c}") for c in "xyz"], axis=1)
    else:
        sel = [r for r in rows if str(r.get("mode", "")).lower() == "track"]
        if not sel:
            return {}

        def col(k: str) -> np.ndarray:
            return np.array([float(r.get(k, math.nan)) for r in sel])

        t = col("t_s")
        e = np.stack([col(f"pos_err_enu_m_{c}") for c in "xyz"], axis=1)
    vl = np.stack([col(f"load_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    vu = np.stack([col(f"uav_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    vr = np.stack([col(f"ref_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    return {"t": t - t[0], "e": e, "vl": vl, "vu": vu, "vr": vr}


def _rms_jerk(v: np.ndarray, dt: float) -> float | None:
    if len(v) < 3:
        return None
    j = (v[2:] - 2.0 * v[1:-1] + v[:-2]) / (dt * dt)
    return float(np.sqrt(np.mean(np.sum(j * j, axis=1))))


def mc_row(t_s: float, mode: str, state: Any, step: Any) -> dict[str, Any] | None:
    """A slim row as a `row_fn` (Track only, the columns `run_metrics` reads, the position error
    of the load), for a study of custom rows; the study itself keeps the standard rows of Track
    as columns (`keep_mode`)."""
    if mode != "Track":
        return None
    ref = step.reference
    lp, lv, uv = state.load_pos_enu_m, state.load_vel_enu_m_s, state.uav_vel_enu_m_s
    rp, rv = ref.pos_enu_m, ref.vel_enu_m_s
    return {
        "t_s": t_s, "mode": mode,
        "pos_err_enu_m_x": lp[0] - rp[0], "pos_err_enu_m_y": lp[1] - rp[1], "pos_err_enu_m_z": lp[2] - rp[2],
        "load_vel_enu_m_s_x": lv[0], "load_vel_enu_m_s_y": lv[1], "load_vel_enu_m_s_z": lv[2],
        "uav_vel_enu_m_s_x": uv[0], "uav_vel_enu_m_s_y": uv[1], "uav_vel_enu_m_s_z": uv[2],
        "ref_vel_enu_m_s_x": rv[0], "ref_vel_enu_m_s_y": rv[1], "ref_vel_enu_m_s_z": rv[2],
    }


def run_metrics(rows: Sequence[dict[str, Any]] | RunColumns, summary: dict[str, Any]) -> dict[str, Any]:
    """Per-run metrics over the Track phase (see the module docstring) + the series for averaging."""
    a = _track_arrays(rows)
    out: dict[str, Any] = {
        "completed": bool(summary.get("completed")),
        "reason": summary.get("reason"),
        "lift_time_s": summary.get("lift_time_s"),
        "track_samples": 0,
        "l2_err_m_s05": None,
        "err_max_m": None,
        "err_rms_m": None,
        "load_rms_jerk_m_s3": None,
        "uav_rms_jerk_m_s3": None,
    }
    if not a or len(a["t"]) < 2:
        return out
    t = a["t"]
    dt = float(np.median(np.diff(t)))
    en = np.linalg.norm(a["e"], axis=1)
    finite = np.isfinite(en)
    out.update(
        track_samples=len(t),
        l2_err_m_s05=float(math.sqrt(np.sum(en[finite] ** 2) * dt)),
        err_max_m=float(en[finite].max()),
        err_rms_m=float(np.sqrt(np.mean(en[finite] ** 2))),
        load_rms_jerk_m_s3=_rms_jerk(a["vl"], dt),
        uav_rms_jerk_m_s3=_rms_jerk(a["vu"], dt),
    )
    out["_series"] = {
        "dt": dt,
        "err_norm": en,
        "load_speed": np.linalg.norm(a["vl"], axis=1),
        "ref_speed": np.linalg.norm(a["vr"], axis=1),
    }
    return out
