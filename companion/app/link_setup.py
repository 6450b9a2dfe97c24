"""Setting up a link that may be bad: telemetry rates that are verified, parameter reads that
retry with backoff, and a record of what was read and what was assumed.

A SET_MESSAGE_INTERVAL is believed only when the stream it asked for is seen at the rate: the
ACK (or its absence) is recorded, but on a lossy radio an ACK can be lost while the rate holds,
and an autopilot can ACK a rate that it does not send. The observed rate is counted in the
vehicle's own sample time (time_boot_ms / time_usec), so it is the rate the control loop gets
after loss, and it means the same in real time and on a simulator's clock.

`RateMeter` is fed by the app's receive callback while the link is being set up (one dict
update per message; nothing afterwards). The rest is asyncio over a `Backend`; no printing.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from companion.link.backend import RESULT_NAMES, Backend

ATTITUDE_QUATERNION = 31
LOCAL_POSITION_NED = 32
ODOMETRY = 331
STREAM_NAMES = {
    ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    ODOMETRY: "ODOMETRY",
}

_IDS_BY_NAME = {name: msg_id for msg_id, name in STREAM_NAMES.items()}

# a stream holds when at least this share of the asked rate arrives: a 30 % loss still holds
# (70 %), a stream left at PX4's 30 Hz default under a 100 Hz request does not
MIN_RATE_FRACTION = 0.5
RATE_TRIES = 5  # SET_MESSAGE_INTERVAL sent at most this often per stream
PARAM_TRIES = 5  # PARAM_REQUEST_READ rounds, the timeout doubling from the first
PARAM_BACKOFF = 2.0


def sample_time_s(msg: Any) -> float | None:
    """The autopilot's time of a state message, seconds."""
    t_us = getattr(msg, "time_usec", None)
    if t_us is not None:
        return float(t_us) * 1e-6
    t_ms = getattr(msg, "time_boot_ms", None)
    return None if t_ms is None else float(t_ms) * 1e-3


class RateMeter:
    """Counts each (compid, message id) with the sample times of the first and last one since
    `restart()`; rate = (n − 1) / (t_last − t_first) in the vehicle's time."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.active = False
        self._seen: dict[tuple[int, int], list[float]] = {}  # key -> [n, t_first, t_last]

    def restart(self) -> None:
        self._seen = {}
        self.active = True

    def stop(self) -> None:
        self.active = False

    def feed(self, msg: Any) -> None:
        if not self.active or msg.get_srcSystem() != self.sysid:
            return
        msg_id = _IDS_BY_NAME.get(msg.get_type())  # by name: MAVSDK's messages carry no id
        if msg_id is None:
            return
        key = (msg.get_srcComponent(), msg_id)
        t = sample_time_s(msg)
        if t is None:
            return
        rec = self._seen.get(key)
        if rec is None:
            self._seen[key] = [1.0, t, t]
        elif t > rec[2]:
            rec[0] += 1.0
            rec[2] = t

    def span_s(self, key: tuple[int, int]) -> float:
        rec = self._seen.get(key)
        return 0.0 if rec is None else rec[2] - rec[1]

    def rate_hz(self, key: tuple[int, int]) -> float:
        rec = self._seen.get(key)
        if rec is None or rec[2] <= rec[1]:
            return 0.0
        return (rec[0] - 1.0) / (rec[2] - rec[1])


@dataclass
class StreamCheck:
    """One telemetry stream: what was asked, what the autopilot answered, what arrived."""

    compid: int
    msg_id: int
    requested_hz: float
    # a stream the vehicle may not send at all (PX4's ODOMETRY beside ATTITUDE_QUATERNION and
    # LOCAL_POSITION_NED): absent is fine, present means the control loop runs on it
    optional: bool = False
    tries: int = 0
    ack: str = "none"  # the last ACK's result name, "TIMEOUT", or "n/a" (backend sees no ACKs)
    observed_hz: float = 0.0
    holds: bool = False

    @property
    def name(self) -> str:
        return f"{STREAM_NAMES.get(self.msg_id, str(self.msg_id))}@{self.compid}"


@dataclass
class ParamRead:
    """One parameter: its value and how many rounds it took, or what was assumed instead."""

    name: str
    value: float | None
    tries: int
    assumed: str = ""  # what the app used when the read failed (said in the log and summary)


@dataclass
class LinkSetupReport:
    streams: list[StreamCheck] = field(default_factory=list)
    params: dict[str, ParamRead] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "streams": {
                s.name: {
                    "requested_hz": s.requested_hz,
                    "observed_hz": round(s.observed_hz, 2),
                    "ack": s.ack,
                    "tries": s.tries,
                    "holds": s.holds,
                }
                for s in self.streams
            },
            "params": {
                p.name: {"value": p.value, "tries": p.tries, **({"assumed": p.assumed} if p.assumed else {})}
                for p in self.params.values()
            },
        }


async def read_param_with_backoff(
    backend: Backend,
    name: str,
    report: LinkSetupReport,
    *,
    first_timeout_s: float = 0.3,
    tries: int = PARAM_TRIES,
    backoff: float = PARAM_BACKOFF,
) -> float | None:
    """Read `name`, each round waiting `backoff` times longer than the one before; the result
    (value or None) is recorded in `report` so a failed read is never silent."""
    timeout = first_timeout_s
    for n in range(1, tries + 1):
        value = await backend.read_param(name, timeout)
        if value is not None:
            report.params[name] = ParamRead(name, value, n)
            return value
        timeout *= backoff
    report.params[name] = ParamRead(name, None, tries)
    return None


def assume(report: LinkSetupReport, name: str, what: str) -> None:
    """Record what the app used in place of a parameter it could not read."""
    p = report.params.get(name)
    if p is not None:
        p.assumed = what


async def verify_telemetry_rates(
    backend: Backend,
    meter: RateMeter,
    streams: list[StreamCheck],
    *,
    wait_samples: Callable[[float], Awaitable[None]],
    window_periods: float = 30.0,
    min_window_s: float = 0.3,
    wall_timeout_s: float = 3.0,
    ack_timeout_s: float = 1.0,
    tries: int = RATE_TRIES,
) -> None:
    """Ask for each stream, watch the rates, ask again for those that do not hold, `tries`
    times at most. `wait_samples(t)` waits (bounded) up to t wall seconds for messages.
    Fills in each StreamCheck; raising is the caller's choice (see `failed_streams`)."""
    pending = list(streams)
    try:
        await _ask_and_watch(
            backend, meter, pending, wait_samples, window_periods, min_window_s, wall_timeout_s,
            ack_timeout_s, tries,
        )
    finally:
        meter.stop()


async def _ask_and_watch(
    backend: Backend,
    meter: RateMeter,
    pending: list[StreamCheck],
    wait_samples: Callable[[float], Awaitable[None]],
    window_periods: float,
    min_window_s: float,
    wall_timeout_s: float,
    ack_timeout_s: float,
    tries: int,
) -> None:
    for _ in range(tries):
        if not pending:
            return
        for s in pending:
            s.tries += 1
            res = await backend.set_message_interval(s.compid, s.msg_id, 1e6 / s.requested_hz, ack_timeout_s)
            s.ack = "n/a" if res is None else RESULT_NAMES.get(res, str(res))
        meter.restart()
        window_s = max(min_window_s, window_periods / max(s.requested_hz for s in pending))
        deadline = time.monotonic() + wall_timeout_s
        keys = [(s.compid, s.msg_id) for s in pending if not s.optional] or [
            (s.compid, s.msg_id) for s in pending
        ]
        while time.monotonic() < deadline and min(meter.span_s(k) for k in keys) < window_s:
            await wait_samples(min(0.1, max(0.0, deadline - time.monotonic())))
        for s in pending:
            s.observed_hz = meter.rate_hz((s.compid, s.msg_id))
            absent = s.optional and meter.span_s((s.compid, s.msg_id)) == 0.0 and s.observed_hz == 0.0
            s.holds = absent or s.observed_hz >= MIN_RATE_FRACTION * s.requested_hz
        pending = [s for s in pending if not s.holds]


def failed_streams(streams: list[StreamCheck]) -> str:
    """One line naming the streams that do not hold, or "" when all do."""
    bad = [s for s in streams if not s.holds]
    return "; ".join(
        f"{s.name} at {s.observed_hz:.0f} Hz of the {s.requested_hz:g} Hz asked "
        f"after {s.tries} requests (last ACK {s.ack})"
        for s in bad
    )


async def sleep_bounded(timeout_s: float, event: asyncio.Event | None = None) -> None:
    """Wait for `event` (the app's telemetry tick) for at most `timeout_s`."""
    if event is None:
        await asyncio.sleep(timeout_s)
        return
    try:
        async with asyncio.timeout(timeout_s):
            await event.wait()
    except TimeoutError:
        pass
