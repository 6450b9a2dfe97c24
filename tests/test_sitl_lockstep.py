"""Lockstep (docs/lockstep.md): the clock advances one period per releasing setpoint; two runs of
the same scripted client give identical telemetry; a silent client makes it fall back to real
time, and answering again resumes lockstep."""

from __future__ import annotations

import contextlib
import dataclasses
import math

import pytest

from companion.link.transport import open_transport
from sitl_sim.server import SitlConfig, SitlServer

Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
BASE = SitlConfig(lockstep=True, lockstep_rate_hz=100.0, lockstep_timeout_s=5.0, seed=11)


@contextlib.asynccontextmanager
async def lockstep_session(mav_client, **cfg):
    # the client listens; the simulator sends to it (udpout), as with PX4 SITL's port 14540
    tr = await open_transport("udpin://127.0.0.1:0")
    port = tr.local_address[1]
    cfg = dataclasses.replace(BASE, connect=f"udpout://127.0.0.1:{port}", **cfg)
    # the client's first HEARTBEAT is dropped (no peer known yet); the sim's first one reaches it
    async with mav_client(tr) as c, SitlServer(cfg) as sim:
        await c.wait(lambda m: m.get_type() == "HEARTBEAT", 5, start=0)
        c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))  # now udpin knows the sim: this starts the clock
        await c.flush()
        yield sim, c


async def scripted_flight(mav_client, periods: int) -> tuple[list[bytes], SitlServer]:
    """A deterministic client: answer every burst; OFFBOARD at period 20, arm at 130, climb."""
    async with lockstep_session(mav_client) as (sim, c):
        received: list[bytes] = []
        # record from the first burst on (before the clock starts the sim may repeat its HEARTBEAT)
        first = await c.wait(lambda m: m.get_type() == "ATTITUDE_QUATERNION", 5, start=0)
        i = c.messages.index(first)
        for k in range(periods):
            st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=i)
            j = c.messages.index(st, i) + 1
            received += [bytes(m.get_msgbuf()) for m in c.messages[i:j]]
            i = j
            assert st.time_boot_ms == k * 10
            if k == 20:
                c.send(c.mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, *[math.nan] * 4))
            if k == 130:
                c.send(c.mav.command_long_encode(1, 1, 400, 0, 1, *[math.nan] * 6))
            thrust = 0.0 if k < 140 else (0.62 if k < 220 else 0.41)
            c.attitude_target(st.time_boot_ms, Q_LEVEL_EAST, thrust)
            await c.flush()
        # the burst of period n: the sim has stepped exactly n periods and waits
        st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=i)
        assert st.time_boot_ms == periods * 10
        assert sim.lockstep_timeouts == 0
        return received, sim


def test_lockstep_two_runs_identical(run_async, mav_client) -> None:
    async def main() -> None:
        n = 300
        a, sim_a = await scripted_flight(mav_client, n)
        b, sim_b = await scripted_flight(mav_client, n)
        assert len(a) > 4 * n
        assert a == b  # every byte of every message, sequence numbers included
        for sim in (sim_a, sim_b):
            assert sim.t_s == pytest.approx(n * 0.01, abs=1e-12)
            assert sim.armed and sim.flight_mode == "OFFBOARD"
        assert sim_a.plant.state == sim_b.plant.state
        assert sim_a.plant.state.uav_pos_enu_m[2] > 0.3  # it really flew

    run_async(main(), 120)


def test_lockstep_waits_for_the_matching_setpoint(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep_session(mav_client) as (sim, c):
            st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=0)
            assert st.time_boot_ms == 0
            # a setpoint with another stamp does not release; the PARAM read behind it is answered
            c.attitude_target(st.time_boot_ms + 7, Q_LEVEL_EAST, 0.0)
            c.send(c.mav.param_request_read_encode(1, 1, b"SIM_LOCKSTEP", -1))
            await c.flush()
            pv = await c.wait(lambda m: m.get_type() == "PARAM_VALUE", 5)
            assert pv.param_id == "SIM_LOCKSTEP"
            assert sim.t_s == 0.0
            assert sim.commander.last_sp_t == 0.0  # ...but it was taken as a setpoint
            c.attitude_target(0, Q_LEVEL_EAST, 0.0)
            await c.flush()
            st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5)
            assert st.time_boot_ms == 10 and sim.t_s == pytest.approx(0.01)
            # the burst of each period: state messages stamped with the period, SYSTEM_TIME last
            burst_start = max(i for i, m in enumerate(c.messages[:-1]) if m.get_type() == "SYSTEM_TIME") + 1
            burst = c.messages[burst_start:]
            types = [(m.get_type(), m.get_srcComponent()) for m in burst]
            for want in [
                ("ATTITUDE_QUATERNION", 1),
                ("LOCAL_POSITION_NED", 1),
                ("ODOMETRY", 1),
                ("ODOMETRY", 197),
            ]:
                assert want in types
            assert types[-1] == ("SYSTEM_TIME", 1)
            assert all(m.time_boot_ms == 10 for m in burst if hasattr(m, "time_boot_ms"))

    run_async(main(), 60)


def test_lockstep_falls_back_to_real_time_and_resumes(run_async, mav_client) -> None:
    async def main() -> None:
        # the fallback is a wall-clock timeout by design; 1 s (not 0.1 s) so that a loaded
        # machine answering the bursts below late never trips a second one
        async with lockstep_session(mav_client, lockstep_timeout_s=1.0) as (sim, c):
            st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=0)
            # silent client: after 1 s wall the sim free-runs in real time
            await sim.run_until(0.2, timeout_s=5)
            assert sim.free_running and sim.lockstep_timeouts == 1
            # answering the current burst locks it again
            for _ in range(3):
                st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5)
                c.attitude_target(st.time_boot_ms, Q_LEVEL_EAST, 0.0)
                await c.flush()
            await sim.wait_for(lambda s: not s.free_running, timeout_s=5)
            assert sim.lockstep_timeouts == 1

    run_async(main(), 60)


def test_lockstep_heartbeat_repeats_until_a_client_speaks(run_async, mav_client) -> None:
    """A client that comes up after the simulator and waits for a HEARTBEAT first still connects."""
    import asyncio
    import socket

    async def main() -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()  # the simulator sends here before anybody listens: its first HEARTBEAT is lost
        cfg = dataclasses.replace(BASE, connect=f"udpout://127.0.0.1:{port}")
        async with SitlServer(cfg) as sim:
            async with asyncio.timeout(5):  # HEARTBEAT + HOME sent (the clock is not running: no ticks)
                while sim.tx_messages < 2:
                    await asyncio.sleep(0)
            tr = await open_transport(f"udpin://127.0.0.1:{port}")
            async with mav_client(tr) as c:
                hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT", 5, start=0)
                assert hb.custom_mode == (4 << 16) | (3 << 24)
                c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))
                await c.flush()
                st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=0)
                assert st.time_boot_ms == 0 and sim.t_s == 0.0

    run_async(main(), 30)
