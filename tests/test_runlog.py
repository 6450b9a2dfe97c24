"""companion.logs.runlog: row derivation, CSV flushing/closing, summary contract and metrics."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from companion.flight.mode_state import Transition
from companion.logs.rows import COLUMNS, make_row
from companion.logs.runlog import CSV_NAME, SUMMARY_NAME, RunLog, read_csv
from companion.logs.summary import compute_summary, track_metrics
from companion.model.state import CargoState, Command, Reference

CONTRACT_KEYS = {"completed", "controller", "phases", "lift_time_s", "track"}
TRACK_KEYS = {"load_pos_err_max_m", "load_pos_err_rms_m", "cable_dir_err_max_deg", "swing_angle_max_deg"}


def _state(t: float, load=(0.0, 0.0, 1.0), uav=(0.0, 0.0, 1.3), uav_v=(0.0, 0.0, 0.0),
           load_v=(0.0, 0.0, 0.0)):
    return CargoState(
        t_s=t,
        uav_pos_enu_m=uav,
        uav_vel_enu_m_s=uav_v,
        uav_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        uav_omega_flu_rad_s=(0.0, 0.0, 0.0),
        load_pos_enu_m=load,
        load_vel_enu_m_s=load_v,
    )


def test_make_row_errors_and_cable_geometry() -> None:
    # load 0.1 m east of its reference; cable tilted 30 degrees about y
    ang = math.radians(30.0)
    load = (1.1, 0.0, 1.0)
    uav = (1.1 + 0.3 * math.sin(ang), 0.0, 1.0 + 0.3 * math.cos(ang))
    ref = Reference(t_s=1.0, pos_enu_m=(1.0, 0.0, 1.0), acc_enu_m_s2=(0.0, 0.0, 0.0))
    cmd = Command(quat_wxyz=(1.0, 0.0, 0.0, 0.0), thrust_n=7.4, debug={"e": 0.5})
    row = make_row(1.0, "Track", _state(1.0, load=load, uav=uav), ref, cmd)
    assert set(row) - {"debug"} <= set(COLUMNS)
    assert row["pos_err_enu_m_x"] == pytest.approx(0.1)
    assert row["pos_err_norm_m"] == pytest.approx(0.1)
    assert row["cable_len_m"] == pytest.approx(0.3)
    assert row["swing_angle_deg"] == pytest.approx(30.0)
    # desired direction is vertical for zero reference acceleration → error = swing
    assert row["cable_dir_err_deg"] == pytest.approx(30.0)
    assert row["debug"] == {"e": 0.5}


def test_make_row_desired_cable_direction_follows_acceleration() -> None:
    g = 9.81
    ref = Reference(t_s=0.0, pos_enu_m=(0.0, 0.0, 1.0), acc_enu_m_s2=(g, 0.0, 0.0))
    # cable at 45 degrees towards +x: exactly what a load accelerating at g east needs
    uav = (0.3 / math.sqrt(2), 0.0, 1.0 + 0.3 / math.sqrt(2))
    row = make_row(0.0, "Track", _state(0.0, uav=uav), ref, None)
    assert row["cable_dir_des_x"] == pytest.approx(1 / math.sqrt(2))
    assert row["cable_dir_err_deg"] == pytest.approx(0.0, abs=1e-6)
    assert row["swing_angle_deg"] == pytest.approx(45.0)


def test_cable_rate_is_derivative_of_direction() -> None:
    uav = np.array([0.05, 0.02, 1.29])
    load = np.array([0.0, 0.0, 1.0])
    vu = np.array([0.3, -0.1, 0.2])
    vl = np.array([-0.1, 0.05, 0.0])
    dt = 1e-6
    s0 = _state(0.0, load=tuple(load), uav=tuple(uav), uav_v=tuple(vu), load_v=tuple(vl))
    r0 = make_row(0.0, "Track", s0, None, None)
    r1 = make_row(dt, "Track", _state(dt, load=tuple(load + vl * dt), uav=tuple(uav + vu * dt)), None, None)
    for c in "xyz":
        fd = (r1[f"cable_dir_{c}"] - r0[f"cable_dir_{c}"]) / dt
        assert r0[f"cable_dir_rate_1_s_{c}"] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def _rows_for(modes_times):
    rows = []
    ref = Reference(t_s=0.0, pos_enu_m=(0.0, 0.0, 1.0))
    for t, mode, err in modes_times:
        rows.append(make_row(t, mode, _state(t, load=(err, 0.0, 1.0), uav=(err, 0.0, 1.3)), ref, None))
    return rows


def test_compute_summary_phases_and_times() -> None:
    rows = _rows_for([(0.0, "Setup", 0.0), (4.0, "Pull", 0.0), (4.2, "Raise", 0.0),
                      (7.0, "Track", 0.01), (8.0, "Track", -0.03), (9.0, "Track", 0.02)])
    trs = [Transition(4.0, "Setup", "Pull", "cable straight"), Transition(4.2, "Pull", "Raise", "tension"),
           Transition(7.0, "Raise", "Track", "at height")]
    s = compute_summary(rows, trs, completed=True, reason="done", controller="dq", mission_name="m", seed=3,
                        wall_time_s=0.09)
    assert set(s) >= CONTRACT_KEYS
    assert set(s["track"]) >= TRACK_KEYS
    assert [p["mode"] for p in s["phases"]] == ["Setup", "Pull", "Raise", "Track"]
    assert s["phases"][0] == {"mode": "Setup", "start_s": 0.0, "end_s": 4.0, "reason": "cable straight"}
    assert s["phases"][-1]["reason"] == "done"
    assert s["setup_time_s"] == pytest.approx(4.0)
    assert s["pull_time_s"] == pytest.approx(0.2)
    assert s["lift_time_s"] == pytest.approx(7.0)
    assert s["track"]["load_pos_err_max_m"] == pytest.approx(0.03)
    assert s["track"]["load_pos_err_rms_m"] == pytest.approx(math.sqrt((0.01**2 + 0.03**2 + 0.02**2) / 3))
    assert s["real_time_factor"] == pytest.approx(100.0)
    json.dumps(s, allow_nan=False)


def test_lift_time_absent_when_raise_never_finished() -> None:
    rows = _rows_for([(0.0, "Setup", 0.0), (4.0, "Pull", 0.0), (4.2, "Raise", 0.0), (5.0, "Raise", 0.0)])
    trs = [Transition(4.0, "Setup", "Pull", "x"), Transition(4.2, "Pull", "Raise", "y")]
    s = compute_summary(rows, trs, completed=False, reason="aborted: timeout")
    assert s["lift_time_s"] is None
    assert s["track"]["samples"] == 0
    assert s["track"]["load_pos_err_max_m"] is None
    assert s["phases"][-1] == {"mode": "Raise", "start_s": 4.2, "end_s": 5.0, "reason": "aborted: timeout"}


def test_track_metrics_ignore_other_modes() -> None:
    rows = _rows_for([(0.0, "Raise", 5.0), (1.0, "Track", 0.1), (2.0, "Hold", 9.0)])
    m = track_metrics(rows)
    assert m["load_pos_err_max_m"] == pytest.approx(0.1)
    assert m["samples"] == 1


def test_runlog_writes_csv_and_summary(tmp_path) -> None:
    with RunLog(tmp_path / "run", meta={"controller": "dq", "mission_name": "m", "seed": 1}) as rl:
        for row in _rows_for([(0.0, "Setup", 0.0), (1.0, "Track", 0.02)]):
            row["debug"] = {"k": 1.5}
            rl.write_row(row)
        rl.transition(Transition(1.0, "Setup", "Track", "test"))
        rl.close(rl.summarize(completed=True, reason="done"))
    cols = read_csv(tmp_path / "run" / CSV_NAME)
    assert list(cols["t_s"]) == [0.0, 1.0]
    assert list(cols["mode"]) == ["Setup", "Track"]
    assert json.loads(cols["debug_json"][0]) == {"k": 1.5}
    s = json.loads((tmp_path / "run" / SUMMARY_NAME).read_text())
    assert s["completed"] is True and s["controller"] == "dq" and s["seed"] == 1
    assert s["track"]["load_pos_err_max_m"] == pytest.approx(0.02)


def test_runlog_exception_leaves_closed_csv_and_incomplete_summary(tmp_path) -> None:
    out = tmp_path / "crash"
    with pytest.raises(RuntimeError, match="boom"), RunLog(out) as rl:
        for row in _rows_for([(0.0, "Setup", 0.0), (0.01, "Setup", 0.0)]):
            rl.write_row(row)
        raise RuntimeError("boom")
    assert rl.closed
    with open(out / CSV_NAME, newline="") as fh:
        lines = list(csv.reader(fh))
    assert len(lines) == 3 and lines[0] == COLUMNS
    s = json.loads((out / SUMMARY_NAME).read_text())
    assert s["completed"] is False
    assert "boom" in s["reason"]


def test_runlog_keyboard_interrupt_reason(tmp_path) -> None:
    with pytest.raises(KeyboardInterrupt), RunLog(tmp_path) as rl:
        rl.write_row(_rows_for([(0.0, "Setup", 0.0)])[0])
        raise KeyboardInterrupt
    s = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert s["completed"] is False and s["reason"] == "interrupted"


def test_rows_are_on_disk_before_close(tmp_path) -> None:
    rl = RunLog(tmp_path, flush_interval_s=0.0)
    try:
        rl.write_row(_rows_for([(0.0, "Setup", 0.0)])[0])
        with open(tmp_path / CSV_NAME, newline="") as fh:
            assert len(list(csv.reader(fh))) == 2
    finally:
        rl.close()
    assert json.loads((tmp_path / SUMMARY_NAME).read_text())["completed"] is False


def test_summary_nan_becomes_null(tmp_path) -> None:
    rl = RunLog(tmp_path)
    rl.close({"completed": False, "x": float("nan"), "track": {"a": np.float64(1.5)}})
    s = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert s["x"] is None and s["track"]["a"] == 1.5


def test_lift_time_absent_when_raise_aborted() -> None:
    rows = _rows_for([(0.0, "Setup", 0.0), (4.0, "Pull", 0.0), (4.2, "Raise", 0.0), (5.0, "Hover", 0.0)])
    trs = [Transition(4.0, "Setup", "Pull", "x"), Transition(4.2, "Pull", "Raise", "y"),
           Transition(5.0, "Raise", "Hover", "abort: tilt")]
    s = compute_summary(rows, trs, completed=False, reason="aborted")
    assert s["lift_time_s"] is None
    assert s["raise_time_s"] == pytest.approx(0.8)


def test_idle_start_transition_is_not_a_phase() -> None:
    rows = _rows_for([(0.0, "Setup", 0.0), (1.0, "Setup", 0.0)])
    s = compute_summary(rows, [Transition(0.0, "Idle", "Setup", "start")], completed=False, reason="r")
    assert s["phases"] == [{"mode": "Setup", "start_s": 0.0, "end_s": 1.0, "reason": "r"}]


def test_csv_round_trips_awkward_strings_and_floats(tmp_path) -> None:
    rl = RunLog(tmp_path, extra_columns=("note", "count"))
    row = _rows_for([(0.125, "Track", 0.0)])[0]
    row.update(note='a, "quoted"\nline', count=3, pos_err_norm_m=float("nan"), cable_len_m=1.0 / 3.0)
    row["debug"] = {"why": 'x,"y"'}
    rl.write_row(row)
    rl.close()
    cols = read_csv(tmp_path / CSV_NAME)
    assert cols["note"][0] == 'a, "quoted"\nline'
    assert cols["count"][0] == 3.0 and cols["t_s"][0] == 0.125
    assert math.isnan(cols["pos_err_norm_m"][0])
    assert cols["cable_len_m"][0] == pytest.approx(1.0 / 3.0, rel=1e-9)
    assert json.loads(cols["debug_json"][0]) == {"why": 'x,"y"'}
    assert list(cols["mode"]) == ["Track"]


def test_read_csv_drops_a_truncated_last_line(tmp_path) -> None:
    rl = RunLog(tmp_path)
    for row in _rows_for([(0.0, "Setup", 0.0), (0.01, "Setup", 0.0)]):
        rl.write_row(row)
    rl.close()
    text = (tmp_path / CSV_NAME).read_text()
    (tmp_path / CSV_NAME).write_text(text + "0.02,Setup,0.1,0.2")  # a crash mid-line
    cols = read_csv(tmp_path / CSV_NAME)
    assert list(cols["t_s"]) == [0.0, 0.01]
