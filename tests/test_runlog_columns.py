"""companion.logs.columns / column_text: the offline loop's rows kept as columns give the rows
`make_row` gives and the CSV text `RunLog.write_row` writes for them, character for character,
the awkward rows (a rounding tie, a non-finite or non-float debug value, a debug name that is not
plain, csv quoting, an empty debug dict) included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.logs.columns import FLOAT_COLUMNS, RunColumns
from companion.logs.rows import make_row
from companion.logs.runlog import CSV_NAME, RunLog
from companion.logs.summary import compute_summary
from companion.model.state import CargoState, Command, Reference


def _step(i: int) -> tuple[float, str, CargoState, Reference, Command]:
    rng = np.random.default_rng(i)
    v = [float(x) for x in rng.normal(0.0, 1.0, 40)]
    t = 0.01 * i
    s = CargoState(t, (v[0], v[1], 1.3 + v[2]), (v[3], v[4], v[5]), (0.9, 0.1 * v[6], 0.1 * v[7], 0.1 * v[8]),
                   (v[9], v[10], v[11]), (v[12], v[13], 1.0 + 0.01 * v[14]), (v[15], v[16], v[17]))
    ref = Reference(t, (v[18], v[19], v[20]), (v[21], v[22], v[23]), (v[24], v[25], v[26]),
                    (v[27], v[28], v[29]), yaw_rad=v[30], target="uav" if i % 3 == 0 else "load")
    dbg = {"err_m": v[31], "force_z_n": 7.0 + v[32]} if i % 4 else {"att_err_deg": abs(v[33])}
    cmd = Command((0.99, 0.01 * v[34], 0.0, 0.0), 7.0 + v[35], (v[36], v[37], 0.0), (0.0, v[38], v[39]), dbg)
    return t, ("Track" if i > 20 else "Setup"), s, ref, cmd


def _steps() -> list[tuple[float, str, CargoState, Reference, Command]]:
    steps = [_step(i) for i in range(60)]
    t, mode, s, ref, cmd = steps[5]
    steps[5] = (t, mode, s, ref, Command(cmd.quat_wxyz, 12345678905.0, debug=cmd.debug))  # a tie: Python's %
    steps[6][4].debug["err_m"] = math.nan  # JSON null
    steps[7][4].debug["err_m"] = 1  # an int: the general path
    steps[8][4].debug.clear()  # no debug: an empty field
    t, mode, s, ref, cmd = steps[9]
    steps[9] = (t, 'odd, "mode"', s, ref, Command(cmd.quat_wxyz, 1.0, debug={"not plain": 1.0}))
    t, mode, s, ref, cmd = steps[10]
    on_load = CargoState(t, s.load_pos_enu_m, s.uav_vel_enu_m_s, s.uav_quat_wxyz, s.uav_omega_flu_rad_s,
                         s.load_pos_enu_m, s.uav_vel_enu_m_s)
    steps[10] = (t, mode, on_load, ref, cmd)  # no cable length: NaN angles
    return steps


def test_columns_give_make_rows_rows() -> None:
    steps = _steps()
    table = RunColumns(g_m_s2=9.8)
    for st in steps:
        table.append(*st)
    assert len(table) == len(steps)
    for i, (t, mode, s, ref, cmd) in enumerate(steps):
        want = make_row(t, mode, s, ref, cmd, g_m_s2=9.8)
        got = table.row_dict(i)
        assert set(got) == set(want)
        for k, w in want.items():
            if isinstance(w, float) and math.isnan(w):
                assert math.isnan(got[k]), k
            else:
                assert got[k] == w and type(got[k]) is type(w), k
    assert math.isnan(table.row_dict(10)["swing_angle_deg"])
    np.testing.assert_array_equal(table.column("cmd_thrust_n"), [st[4].thrust_n for st in steps])
    keep = RunColumns(keep_mode="Track")
    for st in steps:
        keep.append(*st)
    assert len(keep) == sum(st[1] == "Track" for st in steps) and set(keep.modes) == {"Track"}


@pytest.mark.parametrize("flush_interval_s", [0.0, 60.0])
def test_the_column_text_is_the_dict_rows_text(tmp_path, flush_interval_s: float) -> None:
    steps = _steps()
    by_cols = RunLog(tmp_path / "cols", flush_interval_s=flush_interval_s)
    by_dicts = RunLog(tmp_path / "dicts")
    for st in steps:
        by_cols.append_step(*st)
        by_dicts.write_row(make_row(*st))
    s_cols = by_cols.summarize(completed=True, reason="done")
    s_dicts = by_dicts.summarize(completed=True, reason="done")
    by_cols.close({"completed": True})
    by_dicts.close({"completed": True})
    text = (tmp_path / "cols" / CSV_NAME).read_text()
    assert text == (tmp_path / "dicts" / CSV_NAME).read_text()
    lines = text.splitlines()
    assert len(lines) == 61
    assert '"{""err_m"":null,' in lines[7] and '"{""err_m"":1,' in lines[8] and lines[9].endswith(",")
    assert '"odd, ""mode"""' in lines[10] and ",1.23456789e+10," in lines[6]
    for s in (s_cols, s_dicts):
        s.pop("wall_time_s")
        s.pop("real_time_factor")
    assert s_cols == s_dicts and s_cols["track"]["samples"] == 39


def test_a_run_log_writes_its_table_before_a_dict_row_and_on_transition(tmp_path) -> None:
    steps = _steps()
    rl = RunLog(tmp_path, flush_interval_s=60.0)
    rl.append_step(*steps[0])
    assert len((tmp_path / CSV_NAME).read_text().splitlines()) == 1  # header only: not yet written
    rl.flush()
    assert len((tmp_path / CSV_NAME).read_text().splitlines()) == 2
    rl.append_step(*steps[1])
    rl.write_row(make_row(*steps[2]))
    rl.close({"completed": True})
    lines = (tmp_path / CSV_NAME).read_text().splitlines()
    assert [ln.split(",")[0] for ln in lines[1:]] == ["0", "0.01", "0.02"]


def test_summary_of_columns_is_the_summary_of_their_dicts() -> None:
    steps = _steps()
    table = RunColumns()
    for st in steps:
        table.append(*st)
    a = compute_summary(table, [], completed=True, reason="x")
    b = compute_summary([make_row(*st) for st in steps], [], completed=True, reason="x")
    assert a == b and a["rows"] == 60
    assert len(FLOAT_COLUMNS) == 63
