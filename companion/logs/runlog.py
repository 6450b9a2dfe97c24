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
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight.modes import Transition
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


def _unit3(v: tuple[float, float, float]) -> tuple[tuple[float, float, float], float]:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n < 1e-12:
        return (0.0, 0.0, 0.0), 0.0
    return (v[0] / n, v[1] / n, v[2] / n), n


def _angle_deg3(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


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
    Plain floats (no numpy): this runs at the control rate."""
    up, uv = state.uav_pos_enu_m, state.uav_vel_enu_m_s
    uq, uw = state.uav_quat_wxyz, state.uav_omega_flu_rad_s
    lp, lv = state.load_pos_enu_m, state.load_vel_enu_m_s
    row: dict[str, Any] = {
        "t_s": t_s, "mode": mode,
        "uav_pos_enu_m_x": up[0], "uav_pos_enu_m_y": up[1], "uav_pos_enu_m_z": up[2],
        "uav_vel_enu_m_s_x": uv[0], "uav_vel_enu_m_s_y": uv[1], "uav_vel_enu_m_s_z": uv[2],
        "uav_quat_w": uq[0], "uav_quat_x": uq[1], "uav_quat_y": uq[2], "uav_quat_z": uq[3],
        "uav_omega_flu_rad_s_x": uw[0], "uav_omega_flu_rad_s_y": uw[1], "uav_omega_flu_rad_s_z": uw[2],
        "load_pos_enu_m_x": lp[0], "load_pos_enu_m_y": lp[1], "load_pos_enu_m_z": lp[2],
        "load_vel_enu_m_s_x": lv[0], "load_vel_enu_m_s_y": lv[1], "load_vel_enu_m_s_z": lv[2],
    }
    rel_p = (up[0] - lp[0], up[1] - lp[1], up[2] - lp[2])
    rel_v = (uv[0] - lv[0], uv[1] - lv[1], uv[2] - lv[2])
    qc, dist = _unit3(rel_p)
    if dist > 1e-9:
        radial = qc[0] * rel_v[0] + qc[1] * rel_v[1] + qc[2] * rel_v[2]
        qc_rate = tuple((rel_v[i] - qc[i] * radial) / dist for i in range(3))
        row["swing_angle_deg"] = _angle_deg3(qc, (0.0, 0.0, 1.0))
    else:
        qc_rate = (0.0, 0.0, 0.0)
        row["swing_angle_deg"] = math.nan
    row["cable_len_m"] = dist
    row["cable_dir_x"], row["cable_dir_y"], row["cable_dir_z"] = qc
    row["cable_dir_rate_1_s_x"], row["cable_dir_rate_1_s_y"], row["cable_dir_rate_1_s_z"] = qc_rate

    if ref is not None:
        row["ref_target"] = ref.target
        rp, rv, ra, rj = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2, ref.jerk_enu_m_s3
        mp_, mv = (up, uv) if ref.target == "uav" else (lp, lv)
        ep = (mp_[0] - rp[0], mp_[1] - rp[1], mp_[2] - rp[2])
        ev = (mv[0] - rv[0], mv[1] - rv[1], mv[2] - rv[2])
        qd, fn = _unit3((ra[0], ra[1], ra[2] + g_m_s2))
        if fn > 1e-9:
            along = qd[0] * rj[0] + qd[1] * rj[1] + qd[2] * rj[2]
            qd_rate = tuple((rj[i] - qd[i] * along) / fn for i in range(3))
        else:
            qd_rate = (0.0, 0.0, 0.0)
        row["ref_pos_enu_m_x"], row["ref_pos_enu_m_y"], row["ref_pos_enu_m_z"] = rp
        row["ref_vel_enu_m_s_x"], row["ref_vel_enu_m_s_y"], row["ref_vel_enu_m_s_z"] = rv
        row["ref_acc_enu_m_s2_x"], row["ref_acc_enu_m_s2_y"], row["ref_acc_enu_m_s2_z"] = ra
        row["ref_yaw_rad"] = ref.yaw_rad
        row["pos_err_enu_m_x"], row["pos_err_enu_m_y"], row["pos_err_enu_m_z"] = ep
        row["vel_err_enu_m_s_x"], row["vel_err_enu_m_s_y"], row["vel_err_enu_m_s_z"] = ev
        row["pos_err_norm_m"] = math.sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2])
        row["cable_dir_des_x"], row["cable_dir_des_y"], row["cable_dir_des_z"] = qd
        (row["cable_dir_rate_des_1_s_x"], row["cable_dir_rate_des_1_s_y"],
         row["cable_dir_rate_des_1_s_z"]) = qd_rate
        row["cable_dir_err_deg"] = _angle_deg3(qc, qd) if dist > 1e-9 and fn > 1e-9 else math.nan

    if cmd is not None:
        cq, rf, tq = cmd.quat_wxyz, cmd.body_rate_ff_flu_rad_s, cmd.torque_flu_nm
        row["cmd_quat_w"], row["cmd_quat_x"], row["cmd_quat_y"], row["cmd_quat_z"] = cq
        row["cmd_thrust_n"] = cmd.thrust_n
        row["cmd_rate_ff_flu_rad_s_x"], row["cmd_rate_ff_flu_rad_s_y"], row["cmd_rate_ff_flu_rad_s_z"] = rf
        row["cmd_torque_flu_nm_x"], row["cmd_torque_flu_nm_y"], row["cmd_torque_flu_nm_z"] = tq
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


def _debug_json(dbg: Mapping[str, Any]) -> str:
    """Compact JSON of a controller's debug dict (floats with 10 significant digits, non-finite
    as null); a hand-rolled fast path for the usual plain-name → float dict."""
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
        unknown = [k for k in row if k not in self._colset and k not in self._warned_keys and k != "debug"]
        if unknown:
            self._warned_keys.update(unknown)
            log.warning("run log: dropping columns not in the header: %s", ", ".join(sorted(unknown)))
        dbg = row.get("debug")
        if dbg and "debug_json" in self._colset:
            row = dict(row)
            row["debug_json"] = _debug_json(dbg)
        # floats with 10 significant digits (sub-µm at km scale; repr's 17 double the file), one
        # %-format per row shape (cached), strings quoted as csv does: ~4x faster than csv.writer
        get = row.get
        vals = [get(c, "") for c in self.columns]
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
