"""`SitlConfig`: everything the simulator needs, checked when it is built (docs/sitl.md lists the
fields and their defaults). A bad value raises `SitlConfigError` with one line `field: what`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from companion.link.url import parse_url
from sitl_sim.errors import SitlConfigError
from sitl_sim.plant.faults import FaultConfig
from sitl_sim.plant.params import VehicleParams
from sitl_sim.plant.scenario import Scenario

__all__ = ["SitlConfig"]


@dataclass(frozen=True)
class SitlConfig:
    """Everything the simulator needs; docs/sitl.md lists the fields and their defaults."""

    connect: str = "udpout://127.0.0.1:14540"
    vehicle: VehicleParams | None = None
    scenario: Scenario | None = None
    speed: float = 1.0
    lockstep: bool = False
    lockstep_rate_hz: float = 100.0
    lockstep_timeout_s: float = 1.0
    seed: int = 0
    tick_hz: float = 250.0
    physics_dt_s: float = 0.001
    sysid: int = 1
    compid: int = 1
    load_compid: int = 197
    load_rate_hz: float = 50.0
    load_noise_m: float = 0.0
    load_latency_s: float = 0.0
    faults: FaultConfig = field(default_factory=FaultConfig)
    params: Mapping[str, float] = field(default_factory=dict)
    battery_capacity_mah: float = 5000.0
    statustext_gcs_only: bool = True  # PX4 sends STATUSTEXT only after a GCS-type HEARTBEAT
    # MAVLink 2 signing as PX4 with a provisioned key: everything sent is signed, unsigned
    # commands and setpoints are refused (RADIO_STATUS and the like accepted), timestamps checked
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        parse_url(self.connect)
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise SitlConfigError(f"speed: must be a positive number, got {self.speed!r}")
        if self.lockstep:
            if not self.lockstep_rate_hz > 0:
                raise SitlConfigError("lockstep_rate_hz: must be > 0")
            p_ms = 1000.0 / self.lockstep_rate_hz
            if abs(p_ms - round(p_ms)) > 1e-9 or round(p_ms) < 1:
                raise SitlConfigError(
                    f"lockstep_rate_hz: {self.lockstep_rate_hz:g} Hz is not a whole number of "
                    "milliseconds per period (use 1000, 500, 250, 200, 125, 100, 50, ...)"
                )
            if not self.lockstep_timeout_s > 0:
                raise SitlConfigError("lockstep_timeout_s: must be > 0")
        if not 1 <= self.tick_hz <= 2000:
            raise SitlConfigError("tick_hz: must be in 1..2000")
        if not 1 <= self.load_compid <= 255 or self.load_compid == self.compid:
            raise SitlConfigError(
                f"load_compid: {self.load_compid} must be 1..255 and differ from the autopilot's"
            )
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise SitlConfigError(f"signing_key: must be 32 bytes, got {len(self.signing_key)}")
        if self.load_rate_hz < 0 or self.load_noise_m < 0 or self.load_latency_s < 0:
            raise SitlConfigError("load_rate_hz, load_noise_m, load_latency_s: must be >= 0")
