"""The stand-in's rate-loop kernel against the real PX4's, sample by sample, on a recorded trace.

tests/data/px4_rate_step_trace.csv is what `python -m sitl_sim.hil.rate_trace --px4
../shared/px4-sitl --instance 4 --out ...` recorded on 18 Dec 2026 (cut to the 1 rad/s roll-rate
step): every gyro sample our HIL bridge sent to PX4 (quiet sensors: the true body rate) and the
rotor commands PX4 answered each with. Fed the same gyro sequence and setpoint, the stand-in's
kernel must give PX4's roll torque at every rate-loop sample; with the D term on the difference of
the unfiltered gyro samples (the model before) it was up to 0.096 off (RMS 0.046).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_sim.hil.rate_trace import TraceRow, allocated_torque, compare, read_csv, touchdown_to_disarm
from sitl_sim.plant.inner_loop import InnerLoopGains, mix_normalised

TRACE = Path(__file__).parent / "data" / "px4_rate_step_trace.csv"


def test_the_kernel_gives_px4s_roll_torque_at_every_sample_of_its_rate_step() -> None:
    rows = read_csv(str(TRACE))
    k, cmp = compare(rows, InnerLoopGains())
    assert rows[k].t_s == pytest.approx(17.100)
    after = [c for c in cmp if c[0] >= 0.0]
    assert len(after) == 60  # 0.24 s of 4 ms samples: the rise, the peak and two ring periods
    assert max(abs(px4) for _, px4, _, _ in after) > 0.3  # the step is in the trace
    for t, px4, ours, du in after:
        assert ours == pytest.approx(px4, abs=0.002), f"at {1000 * t:.0f} ms"  # measured max 0.0007
        assert du < 0.002, f"at {1000 * t:.0f} ms"  # each motor command


def test_allocated_torque_inverts_the_mixer_where_nothing_saturates() -> None:
    u = mix_normalised(0.4, (0.2, -0.1, 0.05))
    assert allocated_torque(u) == pytest.approx((0.4, 0.2, -0.1, 0.05), abs=1e-12)


def _row(t: float, armed: bool, on_ground: bool) -> TraceRow:
    return TraceRow(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), armed, on_ground, 0.0 if on_ground else 1.0)


def test_touchdown_to_disarm_reads_the_first_step_on_the_ground_and_the_first_one_disarmed() -> None:
    rows = ([_row(0.004 * i, True, False) for i in range(10)]
            + [_row(0.04 + 0.004 * i, True, True) for i in range(100)]
            + [_row(0.44 + 0.004 * i, False, True) for i in range(5)])
    down, off = touchdown_to_disarm(rows)
    assert down == pytest.approx(0.04) and off == pytest.approx(0.44)
