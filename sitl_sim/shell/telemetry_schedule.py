"""Which telemetry goes out when: the message intervals (PX4's defaults, changed by
SET_MESSAGE_INTERVAL), the lockstep burst (the state messages every period, SYSTEM_TIME last as
the end-of-burst marker), the encoders by message id (in `sitl_sim.wire.telemetry`) and the
load's ODOMETRY with its configured latency and noise."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from sitl_sim.config import SitlConfig
from sitl_sim.plant.physics import PlantState
from sitl_sim.px4.battery import Battery
from sitl_sim.px4.commander import Commander
from sitl_sim.shell.outbox import Outbox
from sitl_sim.wire.messages import (
    ATTITUDE,
    ATTITUDE_QUATERNION,
    AUTOPILOT_VERSION,
    BATTERY_STATUS,
    DEFAULT_RATES_HZ,
    EXTENDED_SYS_STATE,
    GLOBAL_POSITION_INT,
    GPS_RAW_INT,
    HEARTBEAT,
    HIGHRES_IMU,
    HOME_POSITION,
    LOCAL_POSITION_NED,
    LOCKSTEP_ALWAYS,
    NAMED_VALUE_FLOAT,
    ODOMETRY,
    SYS_STATUS,
    SYSTEM_TIME,
)
from sitl_sim.wire.telemetry import Telemetry

Vec3 = tuple[float, float, float]


class TelemetryHost(Protocol):
    """The server's state the telemetry reports."""

    config: SitlConfig
    commander: Commander
    battery: Battery
    home_enu_m: Vec3

    @property
    def t_s(self) -> float: ...

    @property
    def plant_state(self) -> PlantState: ...

    @property
    def landed_state(self) -> int: ...


def _interval_s(rate_hz: float) -> float:
    return 1.0 / rate_hz if rate_hz > 0 else 0.0


class TelemetrySchedule:
    """Intervals, due times and the encoders; ``noise_rng`` draws the load position noise."""

    def __init__(
        self, host: TelemetryHost, telemetry: Telemetry, outbox: Outbox, noise_rng: np.random.Generator
    ) -> None:
        self.host = host
        self.telemetry = telemetry
        self.outbox = outbox
        self.noise_rng = noise_rng
        self.intervals_s: dict[int, float] = {m: _interval_s(r) for m, r in DEFAULT_RATES_HZ.items()}
        self.load_interval_s = _interval_s(host.config.load_rate_hz)
        self._next_due: dict[int, float] = {}
        self._next_load_due = 0.0
        self._load_hist: deque[tuple[float, Vec3, Vec3]] = deque()
        self._enc = self._encoders()

    def _encoders(self) -> dict[int, Callable[[], None]]:
        tm, h = self.telemetry, self.host
        return {
            HEARTBEAT: self.heartbeat,
            SYS_STATUS: lambda: tm.sys_status(h.battery),
            SYSTEM_TIME: lambda: tm.system_time(h.t_s),
            ATTITUDE: lambda: tm.attitude(h.t_s, h.plant_state),
            ATTITUDE_QUATERNION: lambda: tm.attitude_quaternion(h.t_s, h.plant_state),
            LOCAL_POSITION_NED: lambda: tm.local_position(h.t_s, h.plant_state),
            GLOBAL_POSITION_INT: lambda: tm.global_position(h.t_s, h.plant_state, h.home_enu_m),
            GPS_RAW_INT: lambda: tm.gps_raw(h.t_s, h.plant_state),
            HIGHRES_IMU: lambda: tm.highres_imu(h.t_s, h.plant_state),
            BATTERY_STATUS: lambda: tm.battery(h.battery),
            EXTENDED_SYS_STATE: lambda: tm.extended_sys_state(h.landed_state),
            ODOMETRY: lambda: tm.odometry(h.t_s, h.plant_state),
            NAMED_VALUE_FLOAT: lambda: tm.cable(h.t_s, h.plant_state),
            HOME_POSITION: self.home,
            AUTOPILOT_VERSION: self.autopilot_version,
        }

    def send_one(self, mid: int) -> bool:
        """Send message ``mid`` now; False if there is no encoder for it."""
        fn = self._enc.get(mid)
        if fn is None:
            return False
        fn()
        return True

    def emit(self, lockstep: bool) -> None:
        """What is due at this tick (real time), or the whole burst of a lockstep period."""
        t = self.host.t_s
        eps = 1e-9
        if lockstep:
            for mid in LOCKSTEP_ALWAYS:
                self.send_one(mid)
                iv = self.intervals_s.get(mid, 0.0)
                if iv > 0:
                    self._next_due[mid] = t + iv
            self.load_odometry()
            if self.load_interval_s > 0:
                self._next_load_due = t + self.load_interval_s
        for mid, iv in self.intervals_s.items():
            if iv <= 0 or (lockstep and mid == SYSTEM_TIME):
                continue
            due = self._next_due.get(mid, 0.0)
            if t + eps >= due:
                self.send_one(mid)
                nxt = due + iv
                self._next_due[mid] = nxt if nxt > t else t + iv
        if not lockstep and self.load_interval_s > 0 and t + eps >= self._next_load_due:
            self.load_odometry()
            nxt = self._next_load_due + self.load_interval_s
            self._next_load_due = nxt if nxt > t else t + self.load_interval_s
        if lockstep:
            # the end-of-burst marker is part of the lockstep protocol: latency faults do not
            # delay it (the state messages before it are), loss and blackout may drop it
            with self.outbox.undelayed():
                self.send_one(SYSTEM_TIME)

    def set_interval(self, interval_us: float, msg_id: int = ODOMETRY, load: bool = False) -> bool:
        """SET_MESSAGE_INTERVAL: < 0 stops, 0 restores the default; False if refused."""
        if not math.isfinite(interval_us):
            return False
        t = self.host.t_s
        if load:
            if interval_us < 0:
                self.load_interval_s = 0.0
            elif interval_us == 0:
                self.load_interval_s = _interval_s(self.host.config.load_rate_hz)
            else:
                self.load_interval_s = interval_us / 1e6
            self._next_load_due = t
            return True
        if msg_id not in DEFAULT_RATES_HZ:
            return False
        if interval_us < 0:
            self.intervals_s[msg_id] = 0.0
        elif interval_us == 0:
            self.intervals_s[msg_id] = _interval_s(DEFAULT_RATES_HZ[msg_id])
        else:
            self.intervals_s[msg_id] = interval_us / 1e6
        self._next_due[msg_id] = t
        return True

    def heartbeat(self) -> None:
        c = self.host.commander
        self.telemetry.heartbeat(c.armed, c.failsafe_t is not None, c.mode.custom_mode)

    def repeat_heartbeat(self) -> None:
        """The HEARTBEAT again with the same sequence number (lockstep runs stay byte-identical)."""
        mav: Any = self.telemetry.mav
        seq = mav.seq
        mav.seq = (seq - 1) % 256
        self.heartbeat()
        mav.seq = seq

    def home(self) -> None:
        self.telemetry.home(self.host.t_s, self.host.home_enu_m)

    def autopilot_version(self) -> None:
        self.telemetry.autopilot_version()

    def record_load(self, t_s: float, s: PlantState, tick_s: float) -> None:
        """Keep the load's recent states for the latency of its ODOMETRY."""
        cfg = self.host.config
        if self.load_interval_s > 0 or cfg.lockstep:
            hist = self._load_hist
            hist.append((t_s, s.load_pos_enu_m, s.load_vel_enu_m_s))
            horizon = cfg.load_latency_s + 2 * tick_s
            while len(hist) > 2 and hist[1][0] <= t_s - horizon:
                hist.popleft()

    def load_odometry(self) -> None:
        """The load's ODOMETRY as the tracker saw it ``load_latency_s`` ago, with its noise."""
        host = self.host
        t = host.t_s
        lat = host.config.load_latency_s
        hist = self._load_hist
        if hist:
            t_meas, pos, vel = hist[0]
            for item in hist:
                if item[0] <= t - lat + 1e-9:
                    t_meas, pos, vel = item
                else:
                    break
        else:
            s = host.plant_state
            t_meas, pos, vel = t, s.load_pos_enu_m, s.load_vel_enu_m_s
        sigma = host.config.load_noise_m
        if sigma > 0:
            n = self.noise_rng.standard_normal(3)
            pos = (pos[0] + sigma * float(n[0]), pos[1] + sigma * float(n[1]), pos[2] + sigma * float(n[2]))
        self.telemetry.load_odometry(t_meas, pos, vel)
