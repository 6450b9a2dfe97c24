"""The rows of a run as columns: `RunColumns` keeps, per control step, the numbers of the measured
`CargoState`, the active `Reference` and the `Command` sent in one flat list (one `append` per
step, or `append_block` for many steps of one mode at once), the mode, the reference's target and
the command's debug dict; the numbers become float64 columns a block of rows at a time (the raw
layout `R_*`, `raw`), and the derived columns of `companion.logs.rows` (errors, cable direction
and its rate, the desired cable direction, swing and direction-error angles) come from one
compiled pass over many rows, `derive_rows`, the one implementation of those formulas
(`rows.make_row` calls it too).

`column(name)` is one standard column as a float array (`FLOAT_COLUMNS`), `modes` / `targets`
the string columns, `as_dicts()` the rows as `make_row` gives them (for tests and scripts).
Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from companion.jit import jit
from companion.model.state import CargoState, Command, Reference

G_M_S2 = 9.81

XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def _vec_cols(prefix: str, comps: Sequence[str] = XYZ) -> list[str]:
    return [f"{prefix}_{c}" for c in comps]


# the columns of run.csv, in order (the definitions: companion.logs.rows)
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
STRING_COLUMNS = ("mode", "ref_target", "debug_json")
FLOAT_COLUMNS: list[str] = [c for c in COLUMNS if c not in STRING_COLUMNS]

# the raw layout of one row (float64): what append stores
R_T = 0
R_UP, R_UV, R_UQ, R_UW, R_LP, R_LV = 1, 4, 7, 11, 14, 17
R_HAS_REF, R_TARGET_UAV = 20, 21
R_RP, R_RV, R_RA, R_RJ, R_YAW = 22, 25, 28, 31, 34
R_HAS_CMD = 35
R_CQ, R_THRUST, R_RF, R_TQ = 36, 40, 41, 44
N_RAW = 47

# the numbers append keeps per row (ROW_NUMBERS), in raw order without the flags: t and the state (20), the
# reference's vectors and yaw (13), the command (11)
_K_REF = R_HAS_REF
_K_CMD = _K_REF + (R_HAS_CMD - R_RP)
_N_KEPT = _K_CMD + (N_RAW - R_CQ)
ROW_NUMBERS = _N_KEPT

N_FLOAT = len(FLOAT_COLUMNS)
FLOAT_INDEX = {c: i for i, c in enumerate(FLOAT_COLUMNS)}
_F_STATE = FLOAT_INDEX["uav_pos_enu_m_x"]  # the 19 state columns, in RAW order
_F_REF = FLOAT_INDEX["ref_pos_enu_m_x"]  # ref pos, vel, acc, yaw
_F_ERR = FLOAT_INDEX["pos_err_enu_m_x"]  # pos err, vel err, norm, cable len, dir, rate, des, des rate, angles
_F_CMD = FLOAT_INDEX["cmd_quat_w"]  # cmd quat, thrust, rate ff, torque
# the derived block is in this order in COLUMNS (checked once here, so derive_rows can write it)
assert FLOAT_COLUMNS[_F_ERR:_F_CMD] == [
    *(f"pos_err_enu_m_{c}" for c in "xyz"), *(f"vel_err_enu_m_s_{c}" for c in "xyz"), "pos_err_norm_m",
    "cable_len_m", *(f"cable_dir_{c}" for c in "xyz"), *(f"cable_dir_rate_1_s_{c}" for c in "xyz"),
    *(f"cable_dir_des_{c}" for c in "xyz"), *(f"cable_dir_rate_des_1_s_{c}" for c in "xyz"),
    "cable_dir_err_deg", "swing_angle_deg",
]
assert _F_STATE == 1 and _F_REF - _F_STATE == 19 and _F_CMD - _F_REF == 10 + 22 and N_FLOAT == _F_CMD + 11

# the columns a row without a reference / without a command does not have
REF_COLUMNS = frozenset([
    "ref_target", *FLOAT_COLUMNS[_F_REF:_F_REF + 10], *FLOAT_COLUMNS[_F_ERR:_F_ERR + 7],
    *FLOAT_COLUMNS[_F_ERR + 14:_F_ERR + 21]])
CMD_COLUMNS = frozenset(FLOAT_COLUMNS[_F_CMD:])


@jit
def _unit_and_rate(x0: float, x1: float, x2: float, d0: float, d1: float, d2: float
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


@jit
def _angle_deg(c: float) -> float:
    """acos of a cosine clamped to [-1, 1], in degrees (as Python's min(1, max(-1, c)): NaN → -1)."""
    m = c if c > -1.0 else -1.0
    m = m if m < 1.0 else 1.0
    return math.degrees(math.acos(m))


@jit
def _derive_rows(raw: np.ndarray, g_m_s2: float, out: np.ndarray) -> None:
    nan = math.nan
    for i in range(raw.shape[0]):
        r = raw[i]
        o = out[i]
        o[0] = r[R_T]
        for k in range(19):
            o[_F_STATE + k] = r[R_UP + k]
        up0, up1, up2 = r[R_UP], r[R_UP + 1], r[R_UP + 2]
        uv0, uv1, uv2 = r[R_UV], r[R_UV + 1], r[R_UV + 2]
        lp0, lp1, lp2 = r[R_LP], r[R_LP + 1], r[R_LP + 2]
        lv0, lv1, lv2 = r[R_LV], r[R_LV + 1], r[R_LV + 2]
        dist, qc0, qc1, qc2, qr0, qr1, qr2 = _unit_and_rate(up0 - lp0, up1 - lp1, up2 - lp2,
                                                            uv0 - lv0, uv1 - lv1, uv2 - lv2)
        if dist > 1e-9:
            swing = _angle_deg(qc0 * 0.0 + qc1 * 0.0 + qc2 * 1.0)  # qc · (0, 0, 1), as a dot product
        else:
            swing = nan
        b = _F_ERR
        o[b + 7] = dist
        o[b + 8], o[b + 9], o[b + 10] = qc0, qc1, qc2
        o[b + 11], o[b + 12], o[b + 13] = qr0, qr1, qr2
        o[b + 21] = swing
        if r[R_HAS_REF] != 0.0:
            for k in range(9):
                o[_F_REF + k] = r[R_RP + k]
            o[_F_REF + 9] = r[R_YAW]
            rp0, rp1, rp2 = r[R_RP], r[R_RP + 1], r[R_RP + 2]
            rv0, rv1, rv2 = r[R_RV], r[R_RV + 1], r[R_RV + 2]
            if r[R_TARGET_UAV] != 0.0:
                e0, e1, e2 = up0 - rp0, up1 - rp1, up2 - rp2
                f0, f1, f2 = uv0 - rv0, uv1 - rv1, uv2 - rv2
            else:
                e0, e1, e2 = lp0 - rp0, lp1 - rp1, lp2 - rp2
                f0, f1, f2 = lv0 - rv0, lv1 - rv1, lv2 - rv2
            fn, qd0, qd1, qd2, qdr0, qdr1, qdr2 = _unit_and_rate(
                r[R_RA], r[R_RA + 1], r[R_RA + 2] + g_m_s2, r[R_RJ], r[R_RJ + 1], r[R_RJ + 2])
            if dist > 1e-9 and fn > 1e-9:
                dir_err = _angle_deg(qc0 * qd0 + qc1 * qd1 + qc2 * qd2)
            else:
                dir_err = nan
            o[b], o[b + 1], o[b + 2] = e0, e1, e2
            o[b + 3], o[b + 4], o[b + 5] = f0, f1, f2
            o[b + 6] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            o[b + 14], o[b + 15], o[b + 16] = qd0, qd1, qd2
            o[b + 17], o[b + 18], o[b + 19] = qdr0, qdr1, qdr2
            o[b + 20] = dir_err
        else:
            for k in range(10):
                o[_F_REF + k] = nan
            for k in (0, 1, 2, 3, 4, 5, 6, 14, 15, 16, 17, 18, 19, 20):
                o[b + k] = nan
        if r[R_HAS_CMD] != 0.0:
            for k in range(11):
                o[_F_CMD + k] = r[R_CQ + k]
        else:
            for k in range(11):
                o[_F_CMD + k] = nan


def derive_rows(raw: np.ndarray, g_m_s2: float = G_M_S2) -> np.ndarray:
    """The `FLOAT_COLUMNS` of rows in the raw layout (an (n, N_RAW) float64 array): one compiled
    pass (the formulas of the `companion.logs.rows` docstring). A row without a reference
    (`R_HAS_REF` 0) or without a command gets NaN in their columns."""
    out = np.empty((raw.shape[0], N_FLOAT))
    _derive_rows(raw, float(g_m_s2), out)
    return out


def raw_row(t_s: float, state: CargoState, ref: Reference | None, cmd: Command | None) -> tuple[float, ...]:
    """One row in the raw layout."""
    s = state
    if ref is None:
        rpart: tuple[float, ...] = (0.0,) * 15
    else:
        rpart = (1.0, 1.0 if ref.target == "uav" else 0.0, *ref.pos_enu_m, *ref.vel_enu_m_s,
                 *ref.acc_enu_m_s2, *ref.jerk_enu_m_s3, ref.yaw_rad)
    if cmd is None:
        cpart: tuple[float, ...] = (0.0,) * 12
    else:
        cpart = (1.0, *cmd.quat_wxyz, cmd.thrust_n, *cmd.body_rate_ff_flu_rad_s, *cmd.torque_flu_nm)
    return (t_s, *s.uav_pos_enu_m, *s.uav_vel_enu_m_s, *s.uav_quat_wxyz, *s.uav_omega_flu_rad_s,
            *s.load_pos_enu_m, *s.load_vel_enu_m_s, *rpart, *cpart)


# the signature of `RunColumns.append_block` (and RunLog's), for whoever hands rows over in blocks
AppendBlock = Callable[[str, str, np.ndarray, tuple[str, ...], np.ndarray], None]


class RunColumns:
    """The standard rows of one run, kept as columns (see the module docstring). `keep_mode`
    keeps only the rows of that mode (Monte Carlo keeps Track). Rows appended by `append` have
    a reference and a command (as every mission step has)."""

    __slots__ = ("_debug_blocks", "_debugs", "_derived", "_n_derived", "_nums", "_open_start", "_seg_ends",
                 "_segments", "g_m_s2", "keep_mode", "modes", "targets")

    def __init__(self, *, g_m_s2: float = G_M_S2, keep_mode: str | None = None) -> None:
        self.g_m_s2 = float(g_m_s2)
        self.keep_mode = keep_mode
        # the rows' numbers (_N_KEPT a row): blocks as arrays (`_segments`, each ending at row
        # `_seg_ends[i]`), and the rows appended one by one since the last block from row
        # `_open_start` as one flat list (`append` runs every step: list.extend is its cheapest)
        self._segments: list[np.ndarray] = []
        self._seg_ends: list[int] = []
        self._nums: list[float] = []
        self._open_start = 0
        self.modes: list[str] = []
        self.targets: list[str] = []  # the reference's target of every row
        # the command's debug dict of every row (`debugs`); a block's are made when first read:
        # (first row, names, values) of each block not made yet, its rows None until then
        self._debugs: list[dict[str, Any] | None] = []
        self._debug_blocks: list[tuple[int, tuple[str, ...], np.ndarray]] = []
        self._derived = np.empty((0, N_FLOAT))
        self._n_derived = 0

    def __len__(self) -> int:
        return len(self.modes)

    def append(self, t_s: float, mode: str, s: CargoState, ref: Reference, cmd: Command) -> None:
        """One control step's row (runs every step): its numbers added to one flat list, a tuple
        at a time (list.extend of a tuple only counts references: no conversion, no new tuple;
        the numbers become float64 once, a block at a time, in `raw`), the reference's target and
        the command's debug dict (that call's own) kept."""
        if self.keep_mode is not None and mode != self.keep_mode:
            return
        self.modes.append(mode)
        self.targets.append(ref.target)
        self._debugs.append(cmd.debug)
        nums = self._nums
        ext = nums.extend
        nums.append(t_s)
        ext(s.uav_pos_enu_m)
        ext(s.uav_vel_enu_m_s)
        ext(s.uav_quat_wxyz)
        ext(s.uav_omega_flu_rad_s)
        ext(s.load_pos_enu_m)
        ext(s.load_vel_enu_m_s)
        ext(ref.pos_enu_m)
        ext(ref.vel_enu_m_s)
        ext(ref.acc_enu_m_s2)
        ext(ref.jerk_enu_m_s3)
        nums.append(ref.yaw_rad)
        ext(cmd.quat_wxyz)
        nums.append(cmd.thrust_n)
        ext(cmd.body_rate_ff_flu_rad_s)
        ext(cmd.torque_flu_nm)

    def append_block(self, mode: str, target: str, nums: np.ndarray, debug_keys: tuple[str, ...],
                     debug: np.ndarray) -> None:
        """Rows of one mode and target at once (the compiled spans of companion.offline.span):
        `nums` (n, ROW_NUMBERS) the numbers `append` keeps, in its order; `debug` (n, k) the
        values of each row's debug dict under `debug_keys`. The same rows as n `append` calls."""
        if self.keep_mode is not None and mode != self.keep_mode:
            return
        n = nums.shape[0]
        first = len(self.modes)
        if self._nums:  # the rows appended since the last block become a segment of their own
            self._segments.append(np.array(self._nums, dtype=np.float64).reshape(-1, _N_KEPT))
            self._seg_ends.append(first)
            self._nums = []
        self._segments.append(np.array(nums, dtype=np.float64))  # a copy: the caller reuses its array
        self._seg_ends.append(first + n)
        self._open_start = first + n
        self._debug_blocks.append((first, debug_keys, debug.copy()))
        self.modes.extend([mode] * n)
        self.targets.extend([target] * n)
        self._debugs.extend([None] * n)

    @property
    def debugs(self) -> list[dict[str, Any]]:
        """The command's debug dict of every row (a block's made the first time they are read)."""
        if self._debug_blocks:
            for first, keys, vals in self._debug_blocks:
                self._debugs[first:first + vals.shape[0]] = [dict(zip(keys, r)) for r in vals.tolist()]
            self._debug_blocks.clear()
        return self._debugs  # type: ignore[return-value]  # every entry made above

    def _kept(self, start: int, stop: int) -> np.ndarray:
        """The kept numbers of rows start..stop (stop > start), (n, _N_KEPT)."""
        parts = []
        a = 0
        for seg, end in zip(self._segments, self._seg_ends, strict=True):
            if end > start and a < stop:
                parts.append(seg[max(start, a) - a:min(stop, end) - a])
            a = end
        o = self._open_start
        if stop > o:
            lo = max(start, o)
            parts.append(np.array(self._nums[(lo - o) * _N_KEPT:(stop - o) * _N_KEPT],
                                  dtype=np.float64).reshape(stop - lo, _N_KEPT))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def raw(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows start..stop in the raw layout, (n, N_RAW): one numpy conversion of the rows
        appended one by one, the blocks' arrays as they are."""
        stop = len(self) if stop is None else stop
        n = max(0, stop - start)
        out = np.empty((n, N_RAW))
        if not n:
            return out
        k = self._kept(start, stop)
        out[:, R_T:R_HAS_REF] = k[:, :_K_REF]  # t and the state
        out[:, R_RP:R_HAS_CMD] = k[:, _K_REF:_K_CMD]  # the reference's vectors and yaw
        out[:, R_CQ:N_RAW] = k[:, _K_CMD:]  # the command
        out[:, R_HAS_REF] = 1.0
        out[:, R_TARGET_UAV] = [1.0 if tg == "uav" else 0.0 for tg in self.targets[start:stop]]
        out[:, R_HAS_CMD] = 1.0
        return out

    def floats(self, stop: int | None = None) -> np.ndarray:
        """The `FLOAT_COLUMNS` of rows 0..stop, (n, N_FLOAT); rows are derived once, as asked."""
        stop = len(self) if stop is None else stop
        if stop > self._n_derived:
            if stop > self._derived.shape[0]:
                grown = np.empty((max(stop, 2 * self._derived.shape[0], 256), N_FLOAT))
                grown[:self._n_derived] = self._derived[:self._n_derived]
                self._derived = grown
            _derive_rows(self.raw(self._n_derived, stop), self.g_m_s2, self._derived[self._n_derived:stop])
            self._n_derived = stop
        return self._derived[:stop]

    def column(self, name: str) -> np.ndarray:
        """One float column (a name of `FLOAT_COLUMNS`) over all rows (a view: do not modify)."""
        return self.floats()[:, FLOAT_INDEX[name]]

    def row_dict(self, i: int, f: np.ndarray | None = None) -> dict[str, Any]:
        """Row i as `make_row` gives it (floats as Python floats; the debug dict as `debug`)."""
        vals = (self.floats(i + 1) if f is None else f)[i].tolist()
        return as_row_dict(vals, self.modes[i], self.targets[i], self.debugs[i], True, True)

    def as_dicts(self) -> list[dict[str, Any]]:
        """Every row as `make_row` gives it."""
        f = self.floats()
        return [self.row_dict(i, f) for i in range(len(self))]


_FLOAT_NAMES = tuple(FLOAT_COLUMNS)


def as_row_dict(vals: list[float], mode: str, target: str | None, debug: dict[str, Any] | None,
             has_ref: bool, has_cmd: bool) -> dict[str, Any]:
    row: dict[str, Any] = dict(zip(_FLOAT_NAMES, vals))
    row["mode"] = mode
    if has_ref:
        row["ref_target"] = target
    else:
        for c in REF_COLUMNS:
            row.pop(c, None)
    if not has_cmd:
        for c in CMD_COLUMNS:
            row.pop(c, None)
    elif debug:
        row["debug"] = debug
    return row


def warm_up() -> None:
    """Load (or compile, the first time on a machine) `derive_rows`' kernel now."""
    derive_rows(np.zeros((1, N_RAW)))
