"""The fidelity script's pure parts (sitl_sim.hil.fidelity): step metrics and the window in
which PX4's offboard-loss failsafe happened, read from its 1 Hz heartbeats."""

from __future__ import annotations

import math

import pytest

from sitl_sim.hil.fidelity import loss_window, step_metrics
from sitl_sim.hil.session import PX4_MODE_OFFBOARD

POSCTL = 3 << 16


def test_step_metrics_rise_and_overshoot() -> None:
    t = [0.01 * i for i in range(100)]
    y = [min(1.2, 2.0 * ti) for ti in t]  # a ramp to 120 % of a unit step
    rise, over = step_metrics(t, y, 1.0)
    assert rise == pytest.approx(0.40, abs=0.011)  # 10 % at 0.05 s, 90 % at 0.45 s
    assert over == pytest.approx(0.2)
    rise, _ = step_metrics(t, [0.5] * 100, 1.0)
    assert rise == math.inf  # never reaches 90 %


def test_loss_window_is_between_the_last_offboard_beat_and_the_first_one_out() -> None:
    # last setpoint at 10.3; heartbeats each second: 11.0 still OFFBOARD, 12.0 POSCTL
    beats = [(9.0, PX4_MODE_OFFBOARD), (10.0, PX4_MODE_OFFBOARD), (11.0, PX4_MODE_OFFBOARD), (12.0, POSCTL)]
    lo, hi = loss_window(10.3, beats)
    assert lo == pytest.approx(0.7) and hi == pytest.approx(1.7)
    # no OFFBOARD beat after the last setpoint: the window starts at the setpoint
    lo, hi = loss_window(11.5, beats)
    assert lo == 0.0 and hi == pytest.approx(0.5)


def test_track_figures_fit_the_lag_and_the_mean_of_the_track_rows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import csv
    import json

    from sitl_sim.hil.track_ratio import track_figures

    (tmp_path / "summary.json").write_text(json.dumps({"track": {"load_pos_err_max_m": 0.05,
                                                                 "load_pos_err_rms_m": 0.02}}))
    cols = ["mode", "pos_err_enu_m_x", "pos_err_enu_m_y", "ref_vel_enu_m_s_x", "ref_vel_enu_m_s_y"]
    with (tmp_path / "run.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerow(["Raise", 9.0, 9.0, 0.0, 0.0])  # not Track: left out
        for k in range(50):
            vx, vy = 0.02 * k, -0.01 * k
            # a load 30 ms behind its reference plus a constant offset (0.004, -0.002)
            w.writerow(["Track", -0.030 * vx + 0.004, -0.030 * vy - 0.002, vx, vy])
    f_ = track_figures(tmp_path)
    assert f_.max_m == 0.05 and f_.rms_m == 0.02
    assert f_.lag_s == pytest.approx(0.030, abs=1e-9)
    assert f_.mean_xy_m[0] == pytest.approx(-0.030 * 0.49 + 0.004, abs=1e-9)


def test_touchdown_to_disarm_from_the_bridge_samples() -> None:
    from sitl_sim.hil.fidelity import Sample, touchdown_to_disarm

    def smp(t: float, on_ground: bool, armed: bool) -> Sample:
        return Sample(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.4, on_ground, armed)

    ss = ([smp(0.004 * i, False, True) for i in range(50)]  # descending
          + [smp(0.2 + 0.004 * i, True, True) for i in range(2000)]  # on the ground, armed 8 s
          + [smp(8.2 + 0.004 * i, True, False) for i in range(10)])
    assert touchdown_to_disarm(ss) == pytest.approx(8.0)
    with pytest.raises(ValueError, match="did not disarm"):  # never disarmed: no figure
        touchdown_to_disarm(ss[:-10])
