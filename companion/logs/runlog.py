"""Run logs: a CSV of the closed loop at the control rate and the `summary.json` of a run.

Used by both the offline closed loop (`companion simulate`) and the MAVLink app
(`companion fly`), so it knows nothing about either: it takes plain rows and transitions.

- `make_row(...)` builds one row with the standard columns (`COLUMNS`; the command's debug
  dict rides along as `debug` and is written as the JSON column `debug_json`) from a measured
  `CargoState`, the active `Reference`, the `Command` sent and the mode; errors, the cable
  direction and its desired value are derived here, the same way for every controller.
- `RunLog(out_dir)` writes `run.csv` (flushed at least every `flush_interval_s` of wall time,
  on every transition and on close, so an interrupt loses at most that much), records mode
  transitions and writes `summary.json` on `close(summary)`. It is a context manager; on an
  exception it still closes the CSV and writes a summary with `completed: false`.
- `compute_summary(rows, transitions, ...)` derives the summary (phases, setup/pull/raise/lift
  times, tracking metrics over the Track phase) from rows and transitions.

Definitions (the same for every controller, independent of its internals):
- position error = measured position − reference position of the reference's target
  (the load in taut phases, the UAV in slack phases);
- cable direction q_c = (UAV − load)/|UAV − load| (from the load to the UAV, up when hanging);
- desired cable direction q_c^d = (a_ref + g e3)/|a_ref + g e3| (what a load following the
  reference needs, from m_l (a + g e3) = t q_c), its rate from the reference jerk;
- swing angle = angle between q_c and the vertical e3;
- `phases[i].reason` is why phase i ended (the reason of the transition out of it); the last
  phase ends with the run's final reason.

No printing here (`logging` only).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
import time
from collections.abc import Iterable, Mapping, Sequence
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight.mode_state import Transition
from companion.model.state import CargoState, Command, Reference

log = logging.getLogger(__name__)

CSV_NAME = "run.csv"
SUMMARY_NAME = "summary.json"
G_M_S2 = 9.81

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def _vec_cols(prefix: str, comps: Sequence[str] = _XYZ) -> list[str]:
    return [f"{prefix}_{c}" for c in comps]


COLUMNS: list[str] = [
    "t_s",
    "mode",
    *_vec_cols("uav_pos_enu_m"),
    *_vec_cols("uav_vel_enu_m_s"),
    *_vec_cols("uav_quat", _WXYZ),
    *_vec_cols("uav_omega_flu_rad_s"),
    *_vec_cols("load_pos_enu_m"),
    *_vec_cols("load_vel_enu_m_s"),
    "ref_target",
    *_vec_cols("ref_pos_enu_m"),
    *_vec_cols("ref_vel_enu_m_s"),
    *_vec_cols("ref_acc_enu_m_s2"),
    "ref_yaw_rad",
    *_vec_cols("pos_err_enu_m"),
    *_vec_cols("vel_err_enu_m_s"),
    "pos_err_norm_m",
    "cable_len_m",
    *_vec_cols("cable_dir"),
    *_vec_cols("cable_dir_rate_1_s"),
    *_vec_cols("cable_dir_des"),
    *_vec_cols("cable_dir_rate_des_1_s"),
    "cable_dir_err_deg",
    "swing_angle_deg",
    *_vec_cols("cmd_quat", _WXYZ),
    "cmd_thrust_n",
    *_vec_cols("cmd_rate_ff_flu_rad_s"),
    *_vec_cols("cmd_torque_flu_nm"),
    "debug_json",
]


def _unit_and_rate(
    x0: float, x1: float, x2: float, d0: float, d1: float, d2: float
) -> tuple[float, float, float, float, float, float, float]:
    """(|x|, x/|x|, d/dt of x/|x|) for a vector x and its rate d: the rate is the part of d
    across x over |x|. A vector shorter than 1e-12 gives zeros; one up to 1e-9 a zero rate."""
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if n < 1e-12:
        u0 = u1 = u2 = 0.0
        n = 0.0
    else:
        u0, u1, u2 = x0 / n, x1 / n, x2 / n
    if n > 1e-9:
        along = u0 * d0 + u1 * d1 + u2 * d2
        return n, u0, u1, u2, (d0 - u0 * along) / n, (d1 - u1 * along) / n, (d2 - u2 * along) / n
    return n, u0, u1, u2, 0.0, 0.0, 0.0


def make_row(
    t_s: float,
    mode: str,
    state: CargoState,
    ref: Reference | None,
    cmd: Command | None,
    *,
    g_m_s2: float = G_M_S2,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One CSV row with the standard columns (see the module docstring for the definitions).
    Plain floats (no numpy), written out component by component into dict literals: this runs
    at the control rate."""
    up0, up1, up2 = state.uav_pos_enu_m
    uv0, uv1, uv2 = state.uav_vel_enu_m_s
    uq = state.uav_quat_wxyz
    uw = state.uav_omega_flu_rad_s
    lp0, lp1, lp2 = state.load_pos_enu_m
    lv0, lv1, lv2 = state.load_vel_enu_m_s
    rp0, rp1, rp2 = up0 - lp0, up1 - lp1, up2 - lp2
    rv0, rv1, rv2 = uv0 - lv0, uv1 - lv1, uv2 - lv2
    dist, qc0, qc1, qc2, qr0, qr1, qr2 = _unit_and_rate(rp0, rp1, rp2, rv0, rv1, rv2)
    if dist > 1e-9:
        c = qc0 * 0.0 + qc1 * 0.0 + qc2 * 1.0  # qc · (0, 0, 1), as the earlier dot product
        swing = math.degrees(math.acos(min(1.0, max(-1.0, c))))
    else:
        swing = math.nan
    row: dict[str, Any] = {
        "t_s": t_s, "mode": mode,
        "uav_pos_enu_m_x": up0, "uav_pos_enu_m_y": up1, "uav_pos_enu_m_z": up2,
        "uav_vel_enu_m_s_x": uv0, "uav_vel_enu_m_s_y": uv1, "uav_vel_enu_m_s_z": uv2,
        "uav_quat_w": uq[0], "uav_quat_x": uq[1], "uav_quat_y": uq[2], "uav_quat_z": uq[3],
        "uav_omega_flu_rad_s_x": uw[0], "uav_omega_flu_rad_s_y": uw[1], "uav_omega_flu_rad_s_z": uw[2],
        "load_pos_enu_m_x": lp0, "load_pos_enu_m_y": lp1, "load_pos_enu_m_z": lp2,
        "load_vel_enu_m_s_x": lv0, "load_vel_enu_m_s_y": lv1, "load_vel_enu_m_s_z": lv2,
        "swing_angle_deg": swing,
        "cable_len_m": dist,
        "cable_dir_x": qc0, "cable_dir_y": qc1, "cable_dir_z": qc2,
        "cable_dir_rate_1_s_x": qr0, "cable_dir_rate_1_s_y": qr1, "cable_dir_rate_1_s_z": qr2,
    }
    if ref is not None:
        rp, rv, ra, rj = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3
        if ref.target == "uav":
            e0, e1, e2 = up0 - rp[0], up1 - rp[1], up2 - rp[2]
            f0, f1, f2 = uv0 - rv[0], uv1 - rv[1], uv2 - rv[2]
        else:
            e0, e1, e2 = lp0 - rp[0], lp1 - rp[1], lp2 - rp[2]
            f0, f1, f2 = lv0 - rv[0], lv1 - rv[1], lv2 - rv[2]
        a0, a1, a2 = ra[0], ra[1], ra[2] + g_m_s2
        fn, qd0, qd1, qd2, qdr0, qdr1, qdr2 = _unit_and_rate(a0, a1, a2, rj[0], rj[1], rj[2])
        if dist > 1e-9 and fn > 1e-9:
            c = qc0 * qd0 + qc1 * qd1 + qc2 * qd2
            dir_err = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        else:
            dir_err = math.nan
        row.update({
            "ref_target": ref.target,
            "ref_pos_enu_m_x": rp[0], "ref_pos_enu_m_y": rp[1], "ref_pos_enu_m_z": rp[2],
            "ref_vel_enu_m_s_x": rv[0], "ref_vel_enu_m_s_y": rv[1], "ref_vel_enu_m_s_z": rv[2],
            "ref_acc_enu_m_s2_x": ra[0], "ref_acc_enu_m_s2_y": ra[1], "ref_acc_enu_m_s2_z": ra[2],
            "ref_yaw_rad": ref.yaw_rad,
            "pos_err_enu_m_x": e0, "pos_err_enu_m_y": e1, "pos_err_enu_m_z": e2,
            "vel_err_enu_m_s_x": f0, "vel_err_enu_m_s_y": f1, "vel_err_enu_m_s_z": f2,
            "pos_err_norm_m": math.sqrt(e0 * e0 + e1 * e1 + e2 * e2),
            "cable_dir_des_x": qd0, "cable_dir_des_y": qd1, "cable_dir_des_z": qd2,
            "cable_dir_rate_des_1_s_x": qdr0, "cable_dir_rate_des_1_s_y": qdr1,
            "cable_dir_rate_des_1_s_z": qdr2,
            "cable_dir_err_deg": dir_err,
        })
    if cmd is not None:
        cq, rf, tq = cmd.quat_wxyz, cmd.body_rate_ff_flu_rad_s, cmd.torque_flu_nm
        row.update({
            "cmd_quat_w": cq[0], "cmd_quat_x": cq[1], "cmd_quat_y": cq[2], "cmd_quat_z": cq[3],
            "cmd_thrust_n": cmd.thrust_n,
            "cmd_rate_ff_flu_rad_s_x": rf[0], "cmd_rate_ff_flu_rad_s_y": rf[1],
            "cmd_rate_ff_flu_rad_s_z": rf[2],
            "cmd_torque_flu_nm_x": tq[0], "cmd_torque_flu_nm_y": tq[1], "cmd_torque_flu_nm_z": tq[2],
        })
        if cmd.debug:
            row["debug"] = cmd.debug
    if extra:
        row.update(extra)
    return row


def _jsonable(v: Any) -> Any:
    if isinstance(v, float | int | str | bool) or v is None:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v
    try:
        return [_jsonable(x) for x in v]
    except TypeError:
        return str(v)


_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_.\-]+$")


_DEBUG_FMT: dict[tuple[Any, ...], str | None] = {}  # debug keys → one %-format (None: not plain)


def _debug_json(dbg: Mapping[str, Any]) -> str:
    """Compact JSON of a controller's debug dict (floats with 10 significant digits, non-finite
    as null); a hand-rolled fast path for the usual plain-name → float dict: one cached
    %-format per key set when every value is a finite float (the text `_debug_json_items`
    writes, character for character)."""
    vals = tuple(dbg.values())
    if vals and set(map(type, vals)) == {float} and math.isfinite(sum(vals)):
        keys = tuple(dbg)
        fmt = _DEBUG_FMT.get(keys, "")
        if fmt == "":
            plain = all(type(k) is str and _PLAIN_KEY.match(k) for k in keys)
            fmt = "{" + ",".join(f'"{k}":%.10g' for k in keys) + "}" if plain else None
            _DEBUG_FMT[keys] = fmt
        if fmt is not None:
            return fmt % vals
    return _debug_json_items(dbg)


def _debug_json_items(dbg: Mapping[str, Any]) -> str:
    parts = []
    for k, v in dbg.items():
        if type(v) is float and type(k) is str and _PLAIN_KEY.match(k):
            parts.append(f'"{k}":{v:.10g}' if math.isfinite(v) else f'"{k}":null')
        else:
            parts.append(json.dumps(str(k)) + ":" + json.dumps(_jsonable(v), separators=(",", ":")))
    return "{" + ",".join(parts) + "}"


def _clean_json(obj: Any) -> Any:
    """Make a summary JSON-safe: NaN/inf → None, numpy scalars → Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean_json(v) for v in obj]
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


def track_metrics(rows: Sequence[Mapping[str, Any]], mode: str = "track") -> dict[str, Any]:
    """Tracking metrics over the rows whose mode is `mode` (case-insensitive)."""
    sel = [r for r in rows if str(r.get("mode", "")).lower() == mode.lower()]
    out: dict[str, Any] = {
        "samples": len(sel),
        "duration_s": None,
        "load_pos_err_max_m": None,
        "load_pos_err_rms_m": None,
        "load_pos_err_max_abs_axis_m": None,
        "load_vel_err_rms_m_s": None,
        "cable_dir_err_max_deg": None,
        "cable_dir_err_rms_deg": None,
        "swing_angle_max_deg": None,
    }
    if not sel:
        return out
    t = _col(sel, "t_s")
    e = np.stack([_col(sel, f"pos_err_enu_m_{c}") for c in _XYZ], axis=1)
    ev = np.stack([_col(sel, f"vel_err_enu_m_s_{c}") for c in _XYZ], axis=1)
    en = np.linalg.norm(e, axis=1)
    evn = np.linalg.norm(ev, axis=1)
    cde = _col(sel, "cable_dir_err_deg")
    sw = _col(sel, "swing_angle_deg")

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


def compute_summary(
    rows: Sequence[Mapping[str, Any]],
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
        t_start_s = float(rows[0]["t_s"]) if rows else (trs[0].t_s if trs else 0.0)
    if t_end_s is None:
        t_end_s = float(rows[-1]["t_s"]) if rows else (trs[-1].t_s if trs else t_start_s)

    phases: list[dict[str, Any]] = []
    first_mode = trs[0].from_mode if trs else (str(rows[0].get("mode", "")) if rows else "")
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
    clean: dict[str, Any] = _clean_json(summary)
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
        json.dump(_clean_json(dict(summary)), fh, indent=2, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class RunLog:
    """CSV + transitions + summary.json of one run in `out_dir` (created if missing).

    `write_row(row)` appends a row (keys outside `columns` are dropped, with one warning; floats
    are written with 10 significant digits, the in-memory rows keep full precision);
    `transition(t_s, from_mode, to_mode, reason)` records a mode change (and flushes);
    `close(summary)` flushes and closes the CSV and writes `summary.json` (a summary computed
    from the kept rows, `completed: false`, when `summary` is None). `close` is idempotent.
    Used as a context manager, an exception inside the block closes the log with
    `completed: false` and the exception as the reason, then propagates.
    """

    def __init__(
        self,
        out_dir: Path | str,
        *,
        columns: Sequence[str] | None = None,
        extra_columns: Sequence[str] = (),
        flush_interval_s: float = 0.05,
        keep_rows: bool = True,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.out_dir / CSV_NAME
        self.summary_path = self.out_dir / SUMMARY_NAME
        self.columns = list(columns if columns is not None else COLUMNS) + [
            c for c in extra_columns if c not in (columns or COLUMNS)
        ]
        self._colset = set(self.columns)
        self._known = self._colset | {"debug"}
        self.flush_interval_s = flush_interval_s
        self.keep_rows = keep_rows
        self.meta = dict(meta or {})
        self.rows: list[dict[str, Any]] = []
        self.transitions: list[Transition] = []
        self.closed = False
        self._warned_keys: set[str] = set()
        self._t_wall0 = time.perf_counter()
        self._fh = open(self.csv_path, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed in close())
        self._fmt_cache: dict[tuple[type, ...], tuple[str, list[int]]] = {}
        self._fh.write(",".join(self.columns) + "\n")
        self._fh.flush()
        self._last_flush = time.perf_counter()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if self.closed:
            return
        if exc is None:
            self.close(None)
        else:
            if isinstance(exc, KeyboardInterrupt):
                reason = "interrupted"
            else:
                reason = f"error: {exc_type.__name__}: {exc}"
            self.close(self.summarize(completed=False, reason=reason))

    def write_row(self, row: Mapping[str, Any]) -> None:
        if self.closed:
            raise ValueError("RunLog is closed")
        unknown = row.keys() - self._known  # a set difference in C: this runs at the control rate
        if unknown and (unknown := unknown - self._warned_keys):
            self._warned_keys.update(unknown)
            log.warning("run log: dropping columns not in the header: %s", ", ".join(sorted(unknown)))
        dbg = row.get("debug")
        if dbg and "debug_json" in self._colset:
            row = dict(row)
            row["debug_json"] = _debug_json(dbg)
        # floats with 10 significant digits (sub-µm at km scale; repr's 17 double the file), one
        # %-format per row shape (cached), strings quoted as csv does: ~4x faster than csv.writer
        get = row.get
        vals = list(map(get, self.columns, repeat("")))
        sig = tuple(map(type, vals))
        cached = self._fmt_cache.get(sig)
        if cached is None:
            fmt = ",".join("%.10g" if t is float else "%s" for t in sig) + "\n"
            cached = (fmt, [i for i, t in enumerate(sig) if t is str])
            self._fmt_cache[sig] = cached
        fmt, str_idx = cached
        for i in str_idx:
            v = vals[i]
            if "," in v or '"' in v or "\n" in v or "\r" in v:
                vals[i] = '"' + v.replace('"', '""') + '"'
        self._fh.write(fmt % tuple(vals))
        if self.keep_rows:
            self.rows.append(dict(row))
        now = time.perf_counter()
        if now - self._last_flush >= self.flush_interval_s:
            self._fh.flush()
            self._last_flush = now

    def transition(self, tr: Transition) -> None:
        self.transitions.append(tr)
        log.info("t=%.2f s: %s -> %s (%s)", tr.t_s, tr.from_mode, tr.to_mode, tr.reason)
        if not self.closed:
            self._fh.flush()

    def flush(self) -> None:
        if not self.closed:
            self._fh.flush()

    def summarize(self, *, completed: bool, reason: str, **kwargs: Any) -> dict[str, Any]:
        """`compute_summary` over the kept rows and the recorded transitions, with `meta` merged."""
        meta = dict(self.meta)
        extra = dict(meta.pop("extra", {}) or {})
        extra.update(kwargs.pop("extra", {}) or {})
        meta.update(kwargs)
        meta.setdefault("wall_time_s", time.perf_counter() - self._t_wall0)
        return compute_summary(
            self.rows, self.transitions, completed=completed, reason=reason, extra=extra, **meta
        )

    def close(self, summary: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Flush and close the CSV and write summary.json; returns the summary written."""
        if self.closed:
            return dict(summary or {})
        self.closed = True
        try:
            self._fh.flush()
        finally:
            self._fh.close()
        if summary is None:
            summary = self.summarize(completed=False, reason="closed without a summary")
        write_summary(self.summary_path, summary)
        return dict(summary)


def read_csv(path: Path | str) -> dict[str, np.ndarray]:
    """Read a run CSV into columns: numeric columns as float arrays (blank → NaN), others as
    object arrays of strings."""
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            return {}
        raw = [r for r in reader if len(r) == len(header)]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        vals = [r[j] for r in raw]
        try:
            cols[name] = np.array([float(v) if v != "" else math.nan for v in vals], dtype=float)
        except ValueError:
            cols[name] = np.array(vals, dtype=object)
    return cols
