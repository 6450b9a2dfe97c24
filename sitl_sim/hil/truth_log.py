"""The truth of a HIL flight, one row per 4 ms lockstep step: what the companion's run.csv is
compared against (`track_ratio --truth`, docs/px4_tracking.md).

`TruthLog` is a `HilBridge.on_step` callback (it runs in the bridge's thread; rows are appended
under a lock and written once, at the end, by `write`). Columns: sim time, PX4's clock (the
HIL_SENSOR time of the next step, `HilBridge._time_us` convention: 4000 µs + sim time), the
UAV's and the load's true state (ENU/FLU, SI), the rotor commands PX4 sent for this step, its
armed flag and the cable tension.
"""

from __future__ import annotations

import csv
import threading
from pathlib import Path

from sitl_sim.hil.bridge import HilBridge

__all__ = ["TRUTH_COLUMNS", "TruthLog"]

TRUTH_COLUMNS = (
    "t_s", "px4_time_s",
    "uav_pos_enu_m_x", "uav_pos_enu_m_y", "uav_pos_enu_m_z",
    "uav_vel_enu_m_s_x", "uav_vel_enu_m_s_y", "uav_vel_enu_m_s_z",
    "uav_quat_w", "uav_quat_x", "uav_quat_y", "uav_quat_z",
    "uav_omega_flu_rad_s_x", "uav_omega_flu_rad_s_y", "uav_omega_flu_rad_s_z",
    "load_pos_enu_m_x", "load_pos_enu_m_y", "load_pos_enu_m_z",
    "load_vel_enu_m_s_x", "load_vel_enu_m_s_y", "load_vel_enu_m_s_z",
    "rotor_cmd_0", "rotor_cmd_1", "rotor_cmd_2", "rotor_cmd_3", "armed", "cable_tension_n",
)

PX4_CLOCK_OFFSET_S = 0.004  # PX4's time = HIL_SENSOR.time_usec = 4000 µs + sim time


class TruthLog:
    """Collects the truth every lockstep step (call it from the bridge thread); `write` saves it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.rows: list[tuple[float, ...]] = []

    def __call__(self, bridge: HilBridge) -> None:
        s = bridge.state
        row = (s.t_s, s.t_s + PX4_CLOCK_OFFSET_S, *s.uav_pos_enu_m, *s.uav_vel_enu_m_s, *s.uav_quat_wxyz,
               *s.uav_omega_flu_rad_s, *s.load_pos_enu_m, *s.load_vel_enu_m_s, *bridge.rotor_cmd,
               1.0 if bridge.armed else 0.0, s.cable_tension_n)
        with self._lock:
            self.rows.append(row)

    def write(self, path: Path) -> int:
        """Write truth.csv; returns the number of rows."""
        with self._lock:
            rows = list(self.rows)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(TRUTH_COLUMNS)
            w.writerows(rows)
        return len(rows)
