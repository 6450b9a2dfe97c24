"""The run.csv text of rows kept as columns (`companion.logs.columns.RunColumns`): `ColumnText`
writes a block of rows in one compiled call (`float_text.g10_table`), character for character
the text `RunLog.write_row` gives the same rows as dicts: floats as `'%.10g'`, the mode and the
reference's target as they are (csv-quoted when needed), the debug dict as compact JSON in one
quoted field, a column the row does not have left empty.

A row is one of a few kinds, (mode, target, debug keys): the text around its values is fixed per
kind, so it is made once. A row the compiled call cannot write (debug names that are not plain,
a debug value that is not a finite float, a value too close to a rounding tie) is written by the
general path it is given (`general(row_dict) -> line`). Pure: returns text, no I/O.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

import numpy as np

from companion.logs.columns import FLOAT_INDEX, RunColumns
from companion.logs.float_text import g10_table

_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_.\-]+$")
_BLOCK = 2048  # rows per compiled call (bounds the text buffer)


def csv_field(v: str) -> str:
    """A string as csv writes it: quoted (quotes doubled) when it holds , " or a line break."""
    if "," in v or '"' in v or "\n" in v or "\r" in v:
        return '"' + v.replace('"', '""') + '"'
    return v


class ColumnText:
    """The text of `RunColumns` rows under one header (see the module docstring)."""

    __slots__ = ("_ends", "_kinds", "_kstart", "_maxlen", "_nd", "_seps", "fidx", "has_debug", "header")

    def __init__(self, header: Sequence[str]) -> None:
        self.header = list(header)
        self.fidx = np.array([FLOAT_INDEX[c] for c in self.header if c in FLOAT_INDEX], dtype=np.int64)
        self.has_debug = "debug_json" in self.header
        self._kinds: dict[tuple[str, str, tuple[str, ...]], int] = {}
        self._seps = bytearray()
        self._kstart: list[int] = []
        self._nd: list[int] = []
        self._ends = np.zeros((0, 1), dtype=np.int64)
        self._maxlen = 0

    def _kind(self, mode: str, target: str, keys: tuple[str, ...]) -> int:
        """The kind of (mode, target, debug keys): made once; -1 when only the general path can
        write it (a debug name that is not plain)."""
        if not all(type(k) is str and _PLAIN_KEY.match(k) for k in keys):
            self._kinds[(mode, target, keys)] = -1
            return -1
        pieces = [""]
        n_extra = 0
        for j, c in enumerate(self.header):
            sep = "," if j else ""
            if c in FLOAT_INDEX:
                pieces[-1] += sep
                pieces.append("")
            elif c == "mode":
                pieces[-1] += sep + csv_field(mode)
            elif c == "ref_target":
                pieces[-1] += sep + csv_field(target)
            elif c == "debug_json" and keys:
                # {"a":1,"b":2} in one csv field: quoted, its quotes doubled
                pieces[-1] += sep + '"{""' + keys[0] + '"":'
                for k in keys[1:]:
                    pieces.append(',""' + k + '"":')
                pieces.append('}"')
                n_extra = len(keys)
            else:
                pieces[-1] += sep
        pieces[-1] += "\n"
        kd = len(self._kstart)
        self._kstart.append(len(self._seps))
        raw = [p.encode("ascii") for p in pieces]
        ends = np.cumsum([len(r) for r in raw]) + len(self._seps)
        self._seps += b"".join(raw)
        self._nd.append(n_extra)
        width = max(self._ends.shape[1], len(ends))
        grown = np.zeros((kd + 1, width), dtype=np.int64)
        grown[:kd, :self._ends.shape[1]] = self._ends
        grown[kd, :len(ends)] = ends
        self._ends = grown
        self._maxlen = max(self._maxlen, 24 * (len(self.fidx) + n_extra) + sum(len(r) for r in raw))
        self._kinds[(mode, target, keys)] = kd
        return kd

    def _kinds_and_debug(self, table: RunColumns, a: int, b: int) -> tuple[list[int], list[int], list[float]]:
        """Rows a..b: each row's kind, the offset of its debug values in the flat list of them,
        and that list (Python lists: one numpy conversion each; array.extend is slow). A row
        whose debug values are not all floats is of kind -1 (the general path writes it).

        This runs once per row written: consecutive rows mostly share their kind, so the last
        one is kept (the same mode and target objects, equal debug names), and the values' types
        are checked once over the whole block, row by row only when that check fails."""
        kinds = self._kinds
        kind_l: list[int] = []
        doff_l: list[int] = []
        dv: list[float] = []
        has_debug = self.has_debug
        last: tuple[str, str, tuple[str, ...]] | None = None
        last_kd = -1
        for dbg, target, mode in zip(table.debugs[a:b], table.targets[a:b], table.modes[a:b], strict=True):
            keys = tuple(dbg) if has_debug else ()
            if last is not None and mode is last[0] and target is last[1] and keys == last[2]:
                kd = last_kd
            else:
                key = (mode, target, keys)
                known = kinds.get(key)
                kd = self._kind(*key) if known is None else known
                last, last_kd = key, kd
            doff_l.append(len(dv))
            if keys and kd >= 0:
                dv.extend(dbg.values())
            kind_l.append(kd)
        if dv and set(map(type, dv)) != {float}:
            # some row has a value that is not a float: find the rows (row r's values run from
            # its offset to the next row's), take their values out
            kept: list[float] = []
            ends = [*doff_l[1:], len(dv)]
            for r, end in enumerate(ends):
                vals = dv[doff_l[r]:end]
                doff_l[r] = len(kept)
                if set(map(type, vals)) == {float}:
                    kept.extend(vals)
                elif vals:
                    kind_l[r] = -1
            dv = kept
        return kind_l, doff_l, dv

    def text(self, table: RunColumns, start: int, stop: int, general: Callable[[int], str]) -> str:
        """The lines of rows start..stop of `table`; `general(i)` gives row i's line the slow way."""
        parts: list[str] = []
        for a in range(start, stop, _BLOCK):
            b = min(stop, a + _BLOCK)
            parts.append(self._block(table, a, b, general))
        return "".join(parts)

    def _block(self, table: RunColumns, a: int, b: int, general: Callable[[int], str]) -> str:
        f = table.floats(b)[a:b]
        kind_l, doff_l, dv = self._kinds_and_debug(table, a, b)
        kind = np.array(kind_l, dtype=np.int64)
        doff = np.array(doff_l, dtype=np.int64)
        seps = np.frombuffer(bytes(self._seps), dtype=np.uint8)
        kstart = np.array(self._kstart, dtype=np.int64)
        nd = np.array(self._nd, dtype=np.int64)
        dva = np.array(dv, dtype=np.float64) if dv else np.zeros(1)
        out = np.empty(self._maxlen * (b - a) + 1, dtype=np.uint8)
        row_end = np.zeros(b - a, dtype=np.int64)
        parts: list[str] = []
        i = a
        while i < b:
            # rows i..b from the start of `out` (their f, kind and doff from offset i - a)
            j = g10_table(f[i - a:], self.fidx, dva, doff[i - a:], kind[i - a:], nd, seps, kstart,
                          self._ends, i, b, out, row_end[i - a:])
            if j > i:
                parts.append(out[:row_end[j - 1 - a]].tobytes().decode("ascii"))
            if j < b:
                parts.append(general(j))
            i = j + 1
        return "".join(parts)
