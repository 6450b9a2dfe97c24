"""The run log of one run: `RunLog(out_dir)` writes `run.csv` at the control rate (the columns of
`companion.logs.rows`), records mode transitions and writes `summary.json` on close; `read_csv`
reads a run CSV back into columns. Rows come either as dicts (`write_row`, `fly`'s rows with
their extra columns) or one control step at a time into the log's `table` (`append_step`: the
offline loop's rows, kept as columns and written in blocks by `companion.logs.column_text`,
the same text).

Used by both the offline closed loop (`companion simulate`) and the MAVLink app
(`companion fly`), so it knows nothing about either: it takes plain rows and transitions.
`run.csv` is flushed at least every `flush_interval_s` of wall time, on every transition and on
close, so an interrupt loses at most that much. `RunLog` is a context manager; on an exception
it still closes the CSV and writes a summary with `completed: false`. No printing here.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import operator
import re
import time
from collections.abc import Callable, Mapping, Sequence
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight.mode_state import Transition
from companion.logs import float_text
from companion.logs.column_text import ColumnText
from companion.logs.columns import G_M_S2, RunColumns
from companion.logs.columns import warm_up as columns_warm_up
from companion.logs.float_text import G10Template
from companion.logs.rows import COLUMNS
from companion.logs.summary import compute_summary, write_summary
from companion.model.state import CargoState, Command, Reference

log = logging.getLogger(__name__)

CSV_NAME = "run.csv"
SUMMARY_NAME = "summary.json"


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


def _debug_text_parts(keys: tuple[str, ...]) -> tuple[str, list[str]]:
    """The JSON text of a plain-name float dict around its values: the head before the first
    value and the separator after each ('{"a":' 1 ',"b":' 2 '}')."""
    return '{"' + keys[0] + '":', [f',"{k}":' for k in keys[1:]] + ["}"]


_DEBUG_FMT: dict[tuple[Any, ...], tuple[str, G10Template] | None] = {}  # debug keys → (head, floats)


def _debug_json(dbg: Mapping[str, Any]) -> str:
    """Compact JSON of a controller's debug dict (floats with 10 significant digits, non-finite
    as null); a fast path for the usual plain-name → finite float dict: one cached compiled
    template per key set (the text `_debug_json_items` writes, character for character)."""
    vals = tuple(dbg.values())
    if vals and set(map(type, vals)) == {float} and math.isfinite(sum(vals)):
        keys = tuple(dbg)
        if keys not in _DEBUG_FMT:
            plain = all(type(k) is str and _PLAIN_KEY.match(k) for k in keys)
            head, seps = _debug_text_parts(keys)
            _DEBUG_FMT[keys] = (head, G10Template(seps)) if plain else None
        plan = _DEBUG_FMT[keys]
        if plan is not None:
            text = plan[1].text(vals)
            if text is not None:
                return plan[0] + text
    return _debug_json_items(dbg)


def _debug_json_items(dbg: Mapping[str, Any]) -> str:
    parts = []
    for k, v in dbg.items():
        if type(v) is float and type(k) is str and _PLAIN_KEY.match(k):
            parts.append(f'"{k}":{v:.10g}' if math.isfinite(v) else f'"{k}":null')
        else:
            parts.append(json.dumps(str(k)) + ":" + json.dumps(_jsonable(v), separators=(",", ":")))
    return "{" + ",".join(parts) + "}"


class _RowPlan:
    """How to write the rows of one shape (the types of their values, column by column): the
    floats through one `G10Template` (runs of adjacent float columns joined by commas, a NUL
    after each run), placed with the other values by one cached `str.format`; the plain
    `%`-format of the shape when the template gives a value back."""

    __slots__ = ("fallback", "float_get", "fmt", "other_get", "str_idx", "template")

    def __init__(self, sig: tuple[type, ...]) -> None:
        self.fallback = ",".join("%.10g" if t is float else "%s" for t in sig) + "\n"
        self.str_idx = [i for i, t in enumerate(sig) if t is str]
        float_idx = [i for i, t in enumerate(sig) if t is float]
        other_idx = [i for i, t in enumerate(sig) if t is not float]
        # str.format fields: the other values are {0}..{n-1}, the float runs {n}.. in line order
        n_other = len(other_idx)
        seps: list[str] = []
        fields: list[str] = []
        n_runs = 0
        for i, t in enumerate(sig):
            if t is not float:
                fields.append(f"{{{other_idx.index(i)}}}")
            elif i + 1 < len(sig) and sig[i + 1] is float:
                seps.append(",")
            else:
                seps.append("\0")
                fields.append(f"{{{n_other + n_runs}}}")
                n_runs += 1
        self.fmt = ",".join(fields) + "\n"
        self.float_get = operator.itemgetter(*float_idx) if len(float_idx) > 1 else None
        self.other_get = operator.itemgetter(*other_idx) if len(other_idx) > 1 else None
        self.template = G10Template(seps) if len(float_idx) > 1 and len(other_idx) > 1 else None

    def line(self, vals: list[Any]) -> str:
        if self.template is not None:
            assert self.float_get is not None and self.other_get is not None
            text = self.template.text(self.float_get(vals))
            if text is not None:
                return self.fmt.format(*self.other_get(vals), *text.split("\0")[:-1])
        return self.fallback % tuple(vals)


def _tuple_getter(items: Sequence[Any]) -> Callable[[Any], tuple[Any, ...]]:
    """`operator.itemgetter(*items)`, always giving a tuple (itemgetter of one item does not)."""
    if len(items) == 1:
        item = items[0]
        return lambda obj: (obj[item],)
    return operator.itemgetter(*items)


class _ShapePlan:
    """The fast path of `RunLog.write_row` for rows with one set of keys (in order) and one set of
    debug keys, as `make_row` gives them every step: the values read by one `itemgetter` in
    column order, their types checked against the first row's, the floats of the row and of its
    debug dict formatted in one compiled call, the line put together by one `str.format`
    (missing columns empty). A row that does not fit (a type changed, a non-finite debug value,
    a value the template gives back) goes the general way; both write the same text."""

    __slots__ = ("dbg_head", "dbg_types", "fget", "fmt", "get", "oget", "str_pos", "template", "types")

    def __init__(self, columns: Sequence[str], row: Mapping[str, Any], dbg: Mapping[str, Any] | None) -> None:
        present = [c for c in columns if c in row and not (c == "debug_json" and dbg is not None)]
        vals = [row[c] for c in present]
        self.types = tuple(map(type, vals))
        self.get = _tuple_getter(present)
        float_pos = [i for i, t in enumerate(self.types) if t is float]
        other_pos = [i for i, t in enumerate(self.types) if t is not float]
        self.fget = _tuple_getter(float_pos)
        self.oget = _tuple_getter(other_pos)
        self.str_pos = [k for k, i in enumerate(other_pos) if self.types[i] is str]
        where = {c: i for i, c in enumerate(present)}
        n_other = len(other_pos) + (dbg is not None)
        seps: list[str] = []
        fields: list[str] = []
        n_runs = 0
        for c in columns:
            i = where.get(c)
            if c == "debug_json" and dbg is not None:
                fields.append(f"{{{len(other_pos)}}}")
            elif i is None:
                fields.append("")
            elif self.types[i] is not float:
                fields.append(f"{{{other_pos.index(i)}}}")
            elif i + 1 < len(present) and self.types[i + 1] is float and columns.index(present[i + 1]) == (
                    columns.index(c) + 1):
                seps.append(",")
            else:
                seps.append("\0")
                fields.append(f"{{{n_other + n_runs}}}")
                n_runs += 1
        self.dbg_head = ""
        self.dbg_types: tuple[type, ...] = ()
        if dbg is not None:
            self.dbg_head, dbg_seps = _debug_text_parts(tuple(dbg))
            self.dbg_types = (float,) * len(dbg_seps)
            seps.extend([*dbg_seps[:-1], dbg_seps[-1] + "\0"])
        self.fmt = ",".join(fields) + "\n"
        self.template = G10Template(seps)

    def write(self, row: Mapping[str, Any], dbg: Mapping[str, Any] | None) -> tuple[str, str | None] | None:
        """(line, debug_json or None), or None when the row does not fit this plan."""
        vals = self.get(row)
        if tuple(map(type, vals)) != self.types:
            return None
        floats = self.fget(vals)
        if dbg is not None:
            dvals = tuple(dbg.values())
            if tuple(map(type, dvals)) != self.dbg_types or not math.isfinite(sum(dvals)):
                return None
            floats += dvals
        text = self.template.text(floats)
        if text is None:
            return None
        parts = text.split("\0")
        others = list(self.oget(vals))
        for k in self.str_pos:
            v = others[k]
            if "," in v or '"' in v or "\n" in v or "\r" in v:
                others[k] = '"' + v.replace('"', '""') + '"'
        if dbg is None:
            return self.fmt.format(*others, *parts), None
        dj = self.dbg_head + parts[-2]
        return self.fmt.format(*others, '"' + dj.replace('"', '""') + '"', *parts[:-2]), dj


class RunLog:
    """CSV + transitions + summary.json of one run in `out_dir` (created if missing).

    `write_row(row)` appends a row (keys outside `columns` are dropped, with one warning; floats
    are written with 10 significant digits, the in-memory rows keep full precision);
    `transition(t_s, from_mode, to_mode, reason)` records a mode change (and flushes);
    `append_step(t_s, mode, state, ref, cmd)` appends a standard row to `table` (written in
    blocks, at least every `flush_interval_s`, on every transition and on close);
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
        g_m_s2: float = G_M_S2,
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
        # before the first row: a live control loop must not wait for numba (fly's rows are derived
        # by columns' kernel, written by float_text's)
        float_text.warm_up()
        columns_warm_up()
        self._fh = open(self.csv_path, "w", newline="", encoding="utf-8")  # noqa: SIM115 (closed in close())
        self._plans: dict[tuple[type, ...], _RowPlan] = {}
        self._shapes: dict[tuple[tuple[str, ...], tuple[str, ...] | None], _ShapePlan] = {}
        self.table = RunColumns(g_m_s2=g_m_s2)  # the rows of append_step
        self._table_text = ColumnText(self.columns)
        self._table_written = 0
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

    def append_step(self, t_s: float, mode: str, state: CargoState, ref: Reference, cmd: Command) -> None:
        """One control step's standard row (kept in `table`; written in blocks)."""
        self.table.append(t_s, mode, state, ref, cmd)
        self._flush_due()

    def append_block(self, mode: str, target: str, nums: np.ndarray, debug_keys: tuple[str, ...],
                     debug: np.ndarray) -> None:
        """Many control steps' standard rows at once (`RunColumns.append_block`)."""
        self.table.append_block(mode, target, nums, debug_keys, debug)
        self._flush_due()

    def _flush_due(self) -> None:
        """Write and flush the rows not yet written once flush_interval_s has passed."""
        now = time.perf_counter()
        if now - self._last_flush >= self.flush_interval_s:
            self._write_table()
            self._fh.flush()
            self._last_flush = now

    def _write_table(self) -> None:
        """Write the rows of `table` not yet written."""
        n = len(self.table)
        if n > self._table_written and not self.closed:
            self._fh.write(self._table_text.text(self.table, self._table_written, n, self._table_line))
            self._table_written = n

    def _table_line(self, i: int) -> str:
        row = self.table.row_dict(i)
        dbg = row.get("debug") if "debug_json" in self._colset else None
        return self._general_line(row, dbg or None)[0]

    def write_row(self, row: Mapping[str, Any]) -> None:
        if self.closed:
            raise ValueError("RunLog is closed")
        self._write_table()
        dbg = row.get("debug")
        if not dbg or "debug_json" not in self._colset:
            dbg = None
        shape = (tuple(row), tuple(dbg) if dbg is not None else None)
        plan = self._shapes.get(shape)
        written = plan.write(row, dbg) if plan is not None else None
        if written is not None:
            line, dj = written
            self._fh.write(line)
            if self.keep_rows:
                kept = dict(row)
                if dj is not None:
                    kept["debug_json"] = dj
                self.rows.append(kept)
        else:
            kept = self._write_general(row, dbg)
            if self.keep_rows:
                self.rows.append(kept)
            if plan is None and len(self._shapes) < 64 and self._fits_fast_path(row, dbg):
                self._shapes[shape] = _ShapePlan(self.columns, row, dbg)
        now = time.perf_counter()
        if now - self._last_flush >= self.flush_interval_s:
            self._fh.flush()
            self._last_flush = now

    def _fits_fast_path(self, row: Mapping[str, Any], dbg: Mapping[str, Any] | None) -> bool:
        """A shape `_ShapePlan` can write: known keys only, floats and other values both present,
        a debug dict (if any) of plain names and floats, no debug_json of its own beside it."""
        if row.keys() - self._known:
            return False
        types = {type(row[c]) for c in self.columns if c in row and c != "debug_json"}
        if float not in types or len(types) < 2:
            return False
        if dbg is not None:
            plain = all(type(k) is str and _PLAIN_KEY.match(k) for k in dbg)
            return plain and {type(v) for v in dbg.values()} == {float}
        return True

    def _write_general(self, row: Mapping[str, Any], dbg: Mapping[str, Any] | None) -> dict[str, Any]:
        line, kept = self._general_line(row, dbg)
        self._fh.write(line)
        return kept

    def _general_line(self, row: Mapping[str, Any], dbg: Mapping[str, Any] | None
                      ) -> tuple[str, dict[str, Any]]:
        """Any row: unknown keys dropped (one warning), the debug dict as JSON, floats through the
        plan of the row's value types; (its line, a copy of the row as kept, with its debug_json)."""
        unknown = row.keys() - self._known
        if unknown and (unknown := unknown - self._warned_keys):
            self._warned_keys.update(unknown)
            log.warning("run log: dropping columns not in the header: %s", ", ".join(sorted(unknown)))
        row = dict(row)
        if dbg is not None:
            row["debug_json"] = _debug_json(dbg)
        # floats with 10 significant digits (sub-µm at km scale; repr's 17 double the file), the
        # float runs of a row shape formatted in one compiled call (companion.logs.float_text:
        # '%.10g' byte for byte), the rest by one cached format; strings quoted as csv does
        vals = list(map(row.get, self.columns, repeat("")))
        sig = tuple(map(type, vals))
        plan = self._plans.get(sig)
        if plan is None:
            plan = _RowPlan(sig)
            self._plans[sig] = plan
        for i in plan.str_idx:
            v = vals[i]
            if "," in v or '"' in v or "\n" in v or "\r" in v:
                vals[i] = '"' + v.replace('"', '""') + '"'
        return plan.line(vals), row

    def transition(self, tr: Transition) -> None:
        self.transitions.append(tr)
        log.info("t=%.2f s: %s -> %s (%s)", tr.t_s, tr.from_mode, tr.to_mode, tr.reason)
        self.flush()

    def flush(self) -> None:
        if not self.closed:
            self._write_table()
            self._fh.flush()

    def summarize(self, *, completed: bool, reason: str, **kwargs: Any) -> dict[str, Any]:
        """`compute_summary` over the kept rows and the recorded transitions, with `meta` merged."""
        meta = dict(self.meta)
        extra = dict(meta.pop("extra", {}) or {})
        extra.update(kwargs.pop("extra", {}) or {})
        meta.update(kwargs)
        meta.setdefault("wall_time_s", time.perf_counter() - self._t_wall0)
        return compute_summary(
            self.kept_rows, self.transitions, completed=completed, reason=reason, extra=extra, **meta
        )

    @property
    def kept_rows(self) -> RunColumns | list[dict[str, Any]]:
        """The rows the summary is computed from: `table` when rows came by `append_step`."""
        return self.table if len(self.table) else self.rows

    def close(self, summary: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Flush and close the CSV and write summary.json; returns the summary written."""
        if self.closed:
            return dict(summary or {})
        try:
            self._write_table()
            self._fh.flush()
        finally:
            self.closed = True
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
