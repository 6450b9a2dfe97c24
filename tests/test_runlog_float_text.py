"""The run log's compiled float text is Python's `'%.10g' % x`, byte for byte, and a run.csv
written through the fast row path is the file the general path writes, whatever the rows hold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.logs.float_text import G10Template, g10_join, separators
from companion.logs.rows import COLUMNS
from companion.logs.runlog import CSV_NAME, RunLog


def _python(vals: np.ndarray, seps: list[str]) -> str:
    return "".join("%.10g" % v + s for v, s in zip(vals.tolist(), seps, strict=True))  # noqa: UP031 (the spec)


def _check(vals: np.ndarray) -> bool:
    """True when the kernel wrote the values (and then its text is Python's); False when it gave
    them back."""
    seps = [",", ";", "", '"k":', "}"] * (len(vals) // 5 + 1)
    seps = seps[: len(vals)]
    s, ends = separators(seps)
    out = np.empty(32 * len(vals) + len(s) + 16, np.uint8)
    n = g10_join(vals, s, ends, out)
    if n < 0:
        return False
    assert out[:n].tobytes().decode("ascii") == _python(vals, seps)
    return True


def test_special_values_and_edges_are_written_as_python_writes_them() -> None:
    edges = [0.0, -0.0, math.nan, math.inf, -math.inf, 1.0, -1.0, 0.1, 1e-4, 9.99999999949e-5,
             1e-5, 1e9, 9999999999.4, 1e10, 1e16, 1e22, 1e-22, 123456789.0, 0.5, 2.5, 1e-35,
             1e35, 3.14159265358979, -2.718281828459045, 100.0, 1234567.125]
    assert _check(np.array(edges))


@pytest.mark.parametrize("seed", range(4))
def test_random_values_over_every_scale_match_python(seed: int) -> None:
    rng = np.random.default_rng(seed)
    written = 0
    for _ in range(200):
        vals = rng.normal(size=40) * 10.0 ** rng.integers(-34, 34, 40)
        written += _check(vals)
        rounded = np.round(rng.normal(size=40) * 100.0, int(rng.integers(0, 12)))
        written += _check(rounded)
        bits = rng.integers(0, 2**62, 40, dtype=np.int64).view(np.float64)  # arbitrary doubles
        bits = bits[np.isfinite(bits) & ((np.abs(bits) < 1e30) & (np.abs(bits) > 1e-30))]
        written += _check(bits)
    assert written > 300  # most chunks go through the kernel, not back to Python


def test_a_true_tie_is_given_back_to_python() -> None:
    # 12345678905 is exact in binary64 and ends in a 5 past the 10th digit: a tie to even
    s, ends = separators([","])
    out = np.empty(64, np.uint8)
    assert g10_join(np.array([12345678905.0]), s, ends, out) == -1
    assert G10Template([","]).text((12345678905.0,)) is None


def _row(i: int) -> dict[str, object]:
    row: dict[str, object] = {c: 0.001 * i * (k + 1) - 0.3 for k, c in enumerate(COLUMNS)}
    row.update(mode="Track", ref_target="load")
    del row["debug_json"]
    row["debug"] = {"a": 0.5 * i, "b_2": -1e-7 * i, "c.x": 3.0}
    return row


def test_the_fast_row_path_writes_what_the_general_path_writes(tmp_path) -> None:
    rows: list[dict[str, object]] = [_row(i) for i in range(30)]
    rows[5]["cable_len_m"] = True  # a type change: the general path for that row
    rows[6]["debug"] = {"a": math.nan, "b_2": 1.0, "c.x": 2.0}  # non-finite debug value: null
    rows[7]["uav_pos_enu_m_x"] = np.float64(0.30000000000000004)  # numpy scalar: written as %s
    rows[8]["mode"] = 'odd, "quoted"'  # csv quoting
    rows[9]["pos_err_enu_m_x"] = 12345678905.0  # a tie: back to Python's %
    del rows[10]["ref_pos_enu_m_y"]  # a missing column: empty
    rows[11]["swing_angle_deg"] = None
    fast = RunLog(tmp_path / "fast")
    for r in rows:
        fast.write_row(r)
    fast.close({"completed": True})
    general = RunLog(tmp_path / "general")
    for r in rows:
        general.write_row({**r, "_force_general": 1})  # an unknown key: never the fast path
    general.close({"completed": True})
    assert len(fast._shapes) >= 1 and not general._shapes
    text = (tmp_path / "fast" / CSV_NAME).read_text()
    assert text == (tmp_path / "general" / CSV_NAME).read_text()
    lines = text.splitlines()
    assert len(lines) == 31
    assert '"odd, ""quoted"""' in lines[9]
    assert '"{""a"":null,""b_2"":1,""c.x"":2}"' in lines[7]
    assert [r.get("debug_json") for r in fast.rows] == [r.get("debug_json") for r in general.rows]
    assert fast.rows[0]["debug_json"] == '{"a":0,"b_2":-0,"c.x":3}'
