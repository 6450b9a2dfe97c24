"""What `companion fly` is asked to do and what it reports: the exit codes, `FlyOptions`,
`FlyResult` and `FlyError` (a one-line reason with its exit code). Plain data, no I/O."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.errors import CargoDqError
from companion.flight.step import RateFeedForward

EXIT_COMPLETED = 0
EXIT_ERROR = 1  # link, controller or setup failure
EXIT_USAGE = 2  # bad mission / arguments / refused (real hardware without the flag)
EXIT_FAILSAFE = 3  # a failsafe tripped (timeout, tilt, swing, speed, geofence)
EXIT_MODE_LOST = 4  # the vehicle left OFFBOARD under another client's command
EXIT_ABORTED = 5  # the mode machine aborted the mission
EXIT_INTERRUPTED = 130


class FlyError(CargoDqError):
    """A one-line reason to stop before or during the flight, with the exit code to use."""

    def __init__(self, message: str, exit_code: int = EXIT_ERROR) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass
class FlyOptions:
    out_dir: Path
    rate_hz: float = 100.0
    real_hardware: bool = False
    bundled: bool = False  # talking to the in-process simulator started by run_fly
    heartbeat_timeout_s: float = 10.0
    telemetry_wait_s: float = 5.0
    command_timeout_s: float = 1.0
    command_retries: int = 3
    # after OFFBOARD or arming is asked, how long the heartbeat may take to show it before the
    # command is sent again: 2.5 heartbeat periods at MAVLink's 1 Hz, so that a lossy link that
    # drops one or two heartbeats (30 % loss drops both of two 3 % of the time) is not read as
    # a refusal; not shorter than command_timeout_s
    confirm_timeout_s: float = 2.5
    health_interval_s: float = 2.0
    max_flight_s: float = 300.0
    thr_hover_default: float | None = None  # else the vehicle model's
    # the autopilot's MAVLink system id (PX4 SITL instance N is N + 1); the backend talks to it only
    target_system: int = 1
    # how the controller's body-rate feed-forward reaches the autopilot: "lead" (folded into the
    # attitude with the autopilot's MC_*_P, see boundary.SetpointRateLead), "rates" (type_mask 0:
    # only for autopilots that honour rates beside a quaternion; PX4 does not), "none"
    rate_ff: RateFeedForward = "lead"
    # exit paths: Hold/Land is re-sent until the heartbeat confirms it, for at most this long (a
    # blackout can swallow the first commands); after a failsafe the companion keeps listening
    # this long (PX4's own failsafe lands 5 s after its Hold), logging every mode change, until
    # the vehicle is disarmed
    safe_mode_budget_s: float = 10.0
    failsafe_watch_s: float = 8.0


@dataclass
class FlyResult:
    completed: bool
    exit_code: int
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    out_dir: Path | None = None
    stats: dict[str, Any] = field(default_factory=dict)
