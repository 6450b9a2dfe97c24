"""The simulator's bytes on the wire for a scripted lockstep client, over the in-memory pair.

One scripted run touches every part of the server (intake and signature checks, the output queue
with tx latency, telemetry scheduling, vehicle control in OFFBOARD/Hold/Land, commands, the PARAM
protocol). Two runs give the same bytes, datagram by datagram; `python -m tests.test_sitl_wire_bytes`
prints the sha256 of a run, which a refactor that claims "bytes unchanged" quotes before/after.
The signing clock is pinned (it follows the wall clock otherwise), so signed runs repeat too.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import math
import sys
from collections.abc import Iterator
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

import companion.link.signing as signing
from companion.link.transport import MemoryTransport, memory_pair
from sitl_sim.plant.faults import FaultConfig
from sitl_sim.server import SitlConfig, SitlServer

KEY = bytes(range(32))
Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
PINNED_TS = 37_000_000_000_000  # a signing timestamp (10 µs units since 2015): 2026-09
NAN6 = [math.nan] * 6


@contextlib.contextmanager
def pinned_signing_clock() -> Iterator[None]:
    """Every module that took `timestamp_now` by name sees the same fixed clock."""
    real = signing.timestamp_now
    patched = [
        mod
        for name, mod in list(sys.modules.items())
        if (name.startswith(("sitl_sim", "companion.link")) and getattr(mod, "timestamp_now", None) is real)
    ]
    for mod in patched:
        mod.timestamp_now = lambda unix_s=None: PINNED_TS  # type: ignore[attr-defined]
    try:
        yield
    finally:
        for mod in patched:
            mod.timestamp_now = real  # type: ignore[attr-defined]


class Client:
    """A signing pymavlink client on one end of the pair; keeps every datagram it receives."""

    def __init__(self, tr: MemoryTransport, key: bytes | None) -> None:
        self.tr = tr
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = PINNED_TS
        self.unsigned = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
        self.datagrams: list[bytes] = []
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def send(self, msg: Any, signed: bool = True) -> None:
        mav = self.mav if signed else self.unsigned
        self.tr.send_nowait(msg.pack(mav))

    async def until_system_time(self, timeout_s: float) -> Any:
        """Read datagrams until the lockstep burst's SYSTEM_TIME; returns it."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            data = await self.tr.recv_until(deadline)
            assert data is not None, "no SYSTEM_TIME from the simulator in time"
            self.datagrams.append(data)
            for m in self.parser.parse_buffer(data) or ():
                if m.get_type() == "SYSTEM_TIME":
                    return m


def _script(c: Client, k: int, stamp_ms: int) -> None:
    """What the client sends after the burst of period k (besides the releasing setpoint)."""
    mav = c.mav
    if k == 1:
        c.send(mav.heartbeat_encode(6, 8, 0, 0, 0))  # a GCS: STATUSTEXTs go out from now on
    elif k == 3:
        c.send(mav.param_request_list_encode(1, 1))
    elif k == 5:
        c.send(mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
        c.send(mav.param_request_read_encode(1, 1, b"", 2))
    elif k == 7:
        c.send(mav.param_set_encode(1, 1, b"MC_ROLL_P", 5.0, mavlink.MAV_PARAM_TYPE_REAL32))
        c.send(mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
        c.send(mav.param_set_encode(1, 1, b"SIM_LOCKSTEP", 0.0, mavlink.MAV_PARAM_TYPE_INT32))
    elif k == 9:
        c.send(mav.command_long_encode(1, 1, 511, 0, 32, 20_000, *[0.0] * 5))  # ODOMETRY interval
        c.send(mav.command_long_encode(1, 197, 511, 0, 331, 50_000, *[0.0] * 5))  # load odometry
        c.send(mav.command_long_encode(1, 1, 512, 0, 148, *[0.0] * 6))  # AUTOPILOT_VERSION
        c.send(mav.command_long_encode(1, 1, 510, 0, 32, *[0.0] * 6))  # GET_MESSAGE_INTERVAL
    elif k == 11:
        c.send(mav.timesync_encode(0, 12345))
        c.send(mav.ping_encode(777, 3, 0, 0))
        c.send(mav.command_long_encode(1, 1, 400, 0, 1, *NAN6), signed=False)  # refused: unsigned
    elif k == 20:
        c.send(mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, *[math.nan] * 4))  # OFFBOARD
    elif k == 130:
        c.send(mav.command_long_encode(1, 1, 400, 0, 1, *NAN6))  # arm (after 1 s of setpoints)
    elif k == 190:
        c.send(mav.command_int_encode(1, 1, 1, 176, 0, 0, 1, 4, 3, 0, 0, 0, 0.0))  # HOLD
    elif k == 215:
        c.send(mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, *[math.nan] * 4))  # OFFBOARD again
    elif k == 270:
        c.send(mav.command_long_encode(1, 1, 21, 0, *[math.nan] * 7))  # NAV_LAND
    if 210 <= k < 250:
        # position setpoints (type_mask: position + yaw) stamped like the attitude ones
        c.send(
            mav.set_position_target_local_ned_encode(
                stamp_ms, 1, 1, 1, 0b100111111000, 0.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0.3, 0
            )
        )


def _setpoint(c: Client, k: int, stamp_ms: int) -> None:
    thrust = 0.0 if k < 135 else (0.68 if k < 175 else 0.45)
    q = Q_LEVEL_EAST
    c.send(c.mav.set_attitude_target_encode(stamp_ms, 1, 1, 0b00000111, list(q), 0, 0, 0, thrust))


async def scripted_run(periods: int, *, signed: bool, faults: FaultConfig | None = None) -> list[bytes]:
    """The datagrams the simulator sends to a scripted lockstep client over `periods` periods."""
    sim_end, client_end = memory_pair()
    cfg = SitlConfig(
        connect="udpin://127.0.0.1:0",  # not opened: the pair is given
        lockstep=True,
        lockstep_rate_hz=100.0,
        lockstep_timeout_s=60.0,
        seed=7,
        signing_key=KEY if signed else None,
        faults=faults or FaultConfig(),
        load_noise_m=0.01,
        load_latency_s=0.02,
    )
    c = Client(client_end, KEY if signed else None)
    async with SitlServer(cfg, transport=sim_end) as sim:
        c.send(c.mav.heartbeat_encode(18, 8, 0, 0, 0))  # starts the clock (not a GCS yet)
        for k in range(periods):
            st = await c.until_system_time(30.0)
            assert st.time_boot_ms == k * 10
            _script(c, k, st.time_boot_ms)
            _setpoint(c, k, st.time_boot_ms)
        st = await c.until_system_time(30.0)
        assert st.time_boot_ms == periods * 10
        assert sim.lockstep_timeouts == 0
    client_end.close()
    return c.datagrams


def digest(datagrams: list[bytes]) -> str:
    h = hashlib.sha256()
    for d in datagrams:
        h.update(len(d).to_bytes(4, "little"))
        h.update(d)
    return h.hexdigest()


async def both_runs(periods: int) -> tuple[list[bytes], list[bytes]]:
    with pinned_signing_clock():
        signed = await scripted_run(periods, signed=True)
    delayed = await scripted_run(periods, signed=False, faults=FaultConfig(latency_ms=15.0, jitter_ms=5.0))
    return signed, delayed


def _types(datagrams: list[bytes]) -> set[str]:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return {m.get_type() for d in datagrams for m in p.parse_buffer(d) or ()}


def test_a_scripted_lockstep_run_repeats_byte_for_byte(run_async: Any) -> None:
    a_signed, a_delayed = run_async(both_runs(300), 120)
    b_signed, b_delayed = run_async(both_runs(300), 120)
    assert a_signed == b_signed and a_delayed == b_delayed
    assert a_signed != a_delayed
    # the script reached the parts it is meant to cover
    assert {"PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT", "AUTOPILOT_VERSION", "TIMESYNC", "PING"} <= _types(
        a_signed
    )
    assert all(d[0] != 0xFD or d[2] & 0x01 for d in a_signed[:50])  # signed frames (incompat flag)


if __name__ == "__main__":
    s, delayed = asyncio.run(both_runs(300))
    print(f"signed: {len(s)} datagrams, {sum(map(len, s))} bytes, sha256 {digest(s)}")
    print(f"delayed: {len(delayed)} datagrams, {sum(map(len, delayed))} bytes, sha256 {digest(delayed)}")
