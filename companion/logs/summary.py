"""The summary of a run (`summary.json`): `compute_summary(rows, transitions, ...)` derives the
phases, setup/pull/raise/lift times and the tracking metrics over the Track phase
(`track_metrics`) from the rows and transitions; `link_section` is a fly run's link counters;
`write_summary` writes a summary atomically; `clean_json` makes any summary JSON-safe.
`phases[i].reason` is why phase i ended (the reason of the transition out of it); the last phase
ends with the run's final reason. No printing here.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight.mode_state import Transition
from companion.logs.columns import FLOAT_INDEX, XYZ, RunColumns

# the rows of a run: dicts (fly's log), or the offline loop's columns
Rows = Sequence[Mapping[str, Any]] | RunColumns


def clean_json(obj: Any) -> Any:
    """Make a summary JSON-safe: NaN/inf → None, numpy scalars → Python numbers."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _col(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    out = np.empty(len(rows))
    for i, r in enumerate(rows):
        v = r.get(key)
        try:
            out[i] = float(v) if v is not None and v != "" else math.nan
        except (TypeError, ValueError):
            out[i] = math.nan
    return out


def _phase_duration(phases: list[dict[str, Any]], mode: str) -> float | None:
    total = None
    for p in phases:
        if p["mode"].lower() == mode.lower() and p["end_s"] is not None:
            total = (total or 0.0) + p["end_s"] - p["start_s"]
    return total


def _selected(rows: Rows, mode: str) -> tuple[int, Callable[[str], np.ndarray]]:
    """(how many rows have `mode` (case-insensitive), a column of those rows as floats)."""
    want = mode.lower()
    if isinstance(rows, RunColumns):
        mask = np.array([m.lower() == want for m in rows.modes], dtype=bool)
        n = int(mask.sum())

        def tcol(key: str) -> np.ndarray:
            return rows.column(key)[mask] if key in FLOAT_INDEX else np.full(n, math.nan)

        return n, tcol
    sel = [r for r in rows if str(r.get("mode", "")).lower() == want]
    return len(sel), lambda key: _col(sel, key)


def track_metrics(rows: Rows, mode: str = "track") -> dict[str, Any]:
    """Tracking metrics over the rows whose mode is `mode` (case-insensitive)."""
    n_sel, col = _selected(rows, mode)
    out: dict[str, Any] = {
        "samples": n_sel,
        "duration_s": None,
        "load_pos_err_max_m": None,
        "load_pos_err_rms_m": None,
        "load_pos_err_max_abs_axis_m": None,
        "load_vel_err_rms_m_s": None,
        "cable_dir_err_max_deg": None,
        "cable_dir_err_rms_deg": None,
        "swing_angle_max_deg": None,
    }
    if not n_sel:
        return out
    t = col("t_s")
    e = np.stack([col(f"pos_err_enu_m_{c}") for c in XYZ], axis=1)
    ev = np.stack([col(f"vel_err_enu_m_s_{c}") for c in XYZ], axis=1)
    en = np.linalg.norm(e, axis=1)
    evn = np.linalg.norm(ev, axis=1)
    cde = col("cable_dir_err_deg")
    sw = col("swing_angle_deg")

    def finite_max(a: np.ndarray) -> float | None:
        a = a[np.isfinite(a)]
        return float(a.max()) if a.size else None

    def finite_rms(a: np.ndarray) -> float | None:
        a = a[np.isfinite(a)]
        return float(np.sqrt(np.mean(a * a))) if a.size else None

    out.update(
        duration_s=float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        load_pos_err_max_m=finite_max(en),
        load_pos_err_rms_m=finite_rms(en),
        load_pos_err_max_abs_axis_m=[finite_max(np.abs(e[:, i])) for i in range(3)],
        load_vel_err_rms_m_s=finite_rms(evn),
        cable_dir_err_max_deg=finite_max(cde),
        cable_dir_err_rms_deg=finite_rms(cde),
        swing_angle_max_deg=finite_max(sw),
    )
    return out


def _edge(rows: Rows, i: int) -> tuple[float, str]:
    """(t_s, mode) of row i (0 or -1) of non-empty rows."""
    if isinstance(rows, RunColumns):
        return float(rows.column("t_s")[i]), rows.modes[i]
    return float(rows[i]["t_s"]), str(rows[i].get("mode", ""))


def compute_summary(
    rows: Rows,
    transitions: Iterable[Transition],
    *,
    completed: bool,
    reason: str,
    controller: str | None = None,
    mission_name: str | None = None,
    seed: int | None = None,
    t_start_s: float | None = None,
    t_end_s: float | None = None,
    wall_time_s: float | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The summary of a run from its rows and transitions.

    Keys: completed, reason, controller, mission, seed, phases [{mode, start_s, end_s, reason}],
    setup_time_s, pull_time_s, raise_time_s, lift_time_s (start of the run → end of Raise),
    track {...} (see `track_metrics`), sim_time_s, wall_time_s, real_time_factor, rows, plus
    `extra`.
    """
    trs = list(transitions)
    if t_start_s is None:
        t_start_s = _edge(rows, 0)[0] if len(rows) else (trs[0].t_s if trs else 0.0)
    if t_end_s is None:
        t_end_s = _edge(rows, -1)[0] if len(rows) else (trs[-1].t_s if trs else t_start_s)

    phases: list[dict[str, Any]] = []
    first_mode = trs[0].from_mode if trs else (_edge(rows, 0)[1] if len(rows) else "")
    cur_mode, cur_start = first_mode, t_start_s
    for tr in trs:
        if tr.from_mode in ("", "Idle") and not phases and tr.t_s <= t_start_s + 1e-9:
            cur_mode, cur_start = tr.to_mode, tr.t_s
            continue
        phases.append({"mode": cur_mode, "start_s": cur_start, "end_s": tr.t_s, "reason": tr.reason})
        cur_mode, cur_start = tr.to_mode, tr.t_s
    if cur_mode:
        phases.append({"mode": cur_mode, "start_s": cur_start, "end_s": t_end_s, "reason": reason})

    # lift: start of the run -> end of the (last) Raise phase, if a transition ended it
    lift_time = None
    for i, p in enumerate(phases):
        if p["mode"].lower() == "raise" and i + 1 < len(phases) and phases[i + 1]["mode"].lower() in (
            "track", "hold"
        ):
            lift_time = p["end_s"] - t_start_s

    for p in phases:  # the plant clock accumulates float steps: 2.7099999999998 → 2.71
        p["start_s"] = round(p["start_s"], 9)
        p["end_s"] = round(p["end_s"], 9)
    sim_time = t_end_s - t_start_s
    summary: dict[str, Any] = {
        "completed": bool(completed),
        "reason": reason,
        "controller": controller,
        "mission": mission_name,
        "seed": seed,
        "phases": phases,
        "setup_time_s": _phase_duration(phases, "setup"),
        "pull_time_s": _phase_duration(phases, "pull"),
        "raise_time_s": _phase_duration(phases, "raise"),
        "lift_time_s": lift_time,
        "track": track_metrics(rows, "track"),
        "sim_time_s": sim_time,
        "wall_time_s": wall_time_s,
        "real_time_factor": (sim_time / wall_time_s) if wall_time_s and wall_time_s > 0 else None,
        "rows": len(rows),
    }
    if extra:
        summary.update(extra)
    clean: dict[str, Any] = clean_json(summary)
    return clean


def link_section(
    counters: Any,
    *,
    setpoints_sent: int,
    setpoints_received: int | None = None,
    load_rejected: Mapping[str, int] | None = None,
    rate_requested_hz: float | None = None,
    rate_achieved_hz: float | None = None,
    telemetry_rates: Mapping[str, Any] | None = None,
    signing: bool = False,
    require_signing: bool = False,
) -> dict[str, Any]:
    """`summary.json`'s `link` section of a fly run. `counters` is the backend's LinkCounters
    (None: a backend that does not count); `setpoints_received` is what the vehicle accepted,
    when it is known (the bundled simulator); `load_rejected` counts the load samples refused
    per reason (foreign source, implausible, unsigned: companion.link.intake)."""
    lr = dict(load_rejected or {})
    implausible = sum(v for k, v in lr.items() if k != "unsigned")

    def c(name: str) -> int | None:
        return None if counters is None else int(getattr(counters, name))

    return {
        "messages_sent": c("sent"),
        "messages_received": c("received"),
        "setpoints_sent": int(setpoints_sent),
        "setpoints_received": setpoints_received,
        "rejected": {
            "foreign": c("rejected_foreign"),
            "implausible_load": implausible,
            "load_by_reason": lr,
            "bad_crc": c("bad_crc"),
            "bad_signature": c("bad_signature"),
            "unsigned": c("unsigned_rejected"),
            "replay": c("replay_rejected"),
        },
        "dropped": {"rx": c("rx_dropped"), "tx": c("tx_dropped")},
        "rate_requested_hz": rate_requested_hz,
        "rate_achieved_hz": rate_achieved_hz,
        "telemetry": dict(telemetry_rates) if telemetry_rates is not None else None,
        "signing": {"enabled": signing, "required": require_signing},
    }


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    """Write a summary atomically (temp file + rename), so a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(clean_json(dict(summary)), fh, indent=2, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
