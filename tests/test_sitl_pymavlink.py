"""A pymavlink client sees a PX4: identity, telemetry, params, PX4's answers, offboard rules and
the offboard-loss failsafe — the same suite over UDP and over a serial pty pair.

Time is the simulator's: the client paces itself on the telemetry it receives, every wait is a
condition with a wall-clock bound, and the sim runs at 4x real time to keep the suite short.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct

import pytest

from companion.link.transport import open_fd_transport, open_transport
from sitl_sim.server import SitlConfig, SitlServer

HOLD = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16
POSCTL = 3 << 16
NAN = float("nan")
Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))  # FRD→NED for identity ENU/FLU (facing east)


@contextlib.asynccontextmanager
async def session(kind: str, pty_pair, mav_client, **cfg):
    base = SitlConfig(connect="udpin://127.0.0.1:0", seed=3, speed=4.0)
    if kind == "serial":
        master, slave = pty_pair
        base = dataclasses.replace(base, connect=f"serial://{slave}:115200")
    async with SitlServer(dataclasses.replace(base, **cfg)) as sim:
        if kind == "udp":
            tr = await open_transport(f"udpout://127.0.0.1:{sim.local_address[1]}")
        else:
            tr = await open_fd_transport(master)
        async with mav_client(tr) as client:
            yield sim, client


def is_type(name: str, comp: int | None = 1):
    return lambda m: m.get_type() == name and (comp is None or m.get_srcComponent() == comp)


LINKS = ["udp", "serial"]


@pytest.mark.parametrize("kind", LINKS)
def test_identity_and_telemetry(kind, run_async, pty_pair, mav_client) -> None:
    async def main() -> None:
        async with session(kind, pty_pair, mav_client) as (sim, c):
            hb = await c.wait(is_type("HEARTBEAT"), 5)
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert hb.type == 2 and hb.autopilot == 12
            assert hb.base_mode & 1 and not hb.base_mode & 128
            assert hb.custom_mode == HOLD
            wanted = [
                "ATTITUDE_QUATERNION",
                "ATTITUDE",
                "LOCAL_POSITION_NED",
                "ODOMETRY",
                "GLOBAL_POSITION_INT",
                "GPS_RAW_INT",
                "SYS_STATUS",
                "BATTERY_STATUS",
                "EXTENDED_SYS_STATE",
                "HIGHRES_IMU",
                "NAMED_VALUE_FLOAT",
            ]
            for name in wanted:
                await c.wait(
                    lambda m, n=name: (m.get_type(), m.get_srcComponent()) == (n, 1) or (n, 1) in c.latest,
                    5,
                    start=0,
                )
            load = await c.wait(is_type("ODOMETRY", 197), 5, start=0)
            lat = c.latest
            # Table I start: UAV at ENU (l/2, 0, 0) = NED (0, 0.15, 0); load at the origin
            lp = lat[("LOCAL_POSITION_NED", 1)]
            assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.15, 0.0), abs=1e-6)
            assert (load.x, load.y, load.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
            assert (load.frame_id, load.child_frame_id, load.estimator_type) == (1, 1, 6)
            odo = lat[("ODOMETRY", 1)]
            assert (odo.frame_id, odo.child_frame_id) == (1, 12)
            aq = lat[("ATTITUDE_QUATERNION", 1)]
            assert (aq.q1, aq.q2, aq.q3, aq.q4) == pytest.approx(Q_LEVEL_EAST, abs=1e-6)
            att = lat[("ATTITUDE", 1)]
            assert att.yaw == pytest.approx(math.pi / 2, abs=1e-6) and abs(att.roll) < 1e-6
            ss = lat[("SYS_STATUS", 1)]
            for bit in (32, 1 << 28):  # GPS and PREARM_CHECK present and healthy
                assert ss.onboard_control_sensors_present & bit and ss.onboard_control_sensors_health & bit
            assert lat[("EXTENDED_SYS_STATE", 1)].landed_state == 1
            imu = lat[("HIGHRES_IMU", 1)]
            assert imu.zacc == pytest.approx(-9.81, abs=1e-6) and abs(imu.xacc) < 1e-6
            bat = lat[("BATTERY_STATUS", 1)]
            assert 90 <= bat.battery_remaining <= 100 and bat.voltages[0] > 3500
            gp = lat[("GLOBAL_POSITION_INT", 1)]
            assert gp.lat == pytest.approx(47.397742e7, abs=2) and gp.relative_alt == 0
            gps = lat[("GPS_RAW_INT", 1)]  # a 3D fix where GLOBAL_POSITION_INT puts the vehicle
            assert gps.fix_type == 3 and gps.satellites_visible >= 6
            assert (gps.lat, gps.lon, gps.alt) == (gp.lat, gp.lon, gp.alt)
            names = {m.name for m in c.messages if m.get_type() == "NAMED_VALUE_FLOAT"}
            assert names == {"CBL_TEN_N", "CBL_TAUT"}
            # on request: AUTOPILOT_VERSION and HOME_POSITION
            ack = await c.command(512, 148)
            assert ack.result == 0
            av = await c.wait(is_type("AUTOPILOT_VERSION"), 5, start=0)
            assert av.capabilities & 8192 and av.capabilities & 64
            ack = await c.command(512, 242)
            assert ack.result == 0
            home = await c.wait(is_type("HOME_POSITION"), 5, start=0)
            assert home.latitude == pytest.approx(47.397742e7, abs=2)
            # SET_MESSAGE_INTERVAL: ATTITUDE_QUATERNION at 250 Hz, counted over 1 s of sim time
            assert (await c.command(511, 31, 4000)).result == 0
            t0 = sim.t_s
            start = len(c.messages)
            await sim.run_until(t0 + 1.2, timeout_s=10)
            stamps = [m.time_boot_ms for m in c.messages[start:] if m.get_type() == "ATTITUDE_QUATERNION"]
            in_window = [s for s in stamps if (t0 + 0.1) * 1000 <= s < (t0 + 1.1) * 1000]
            assert 245 <= len(in_window) <= 255
            assert (await c.command(511, 9999, 1000)).result == 2  # unknown stream: DENIED
            # load ODOMETRY rate is set on its own component
            ack = await c.command(511, 331, 10000, target_component=197)
            assert ack.result == 0 and ack.get_srcComponent() == 197
            assert sim.load_interval_s == pytest.approx(0.01)

    run_async(main(), 60)


@pytest.mark.parametrize("kind", LINKS)
def test_params(kind, run_async, pty_pair, mav_client) -> None:
    async def main() -> None:
        async with session(kind, pty_pair, mav_client) as (sim, c):

            def pv(name):
                return lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name

            c.send(c.mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1))
            await c.flush()
            m = await c.wait(pv("MPC_THR_HOVER"), 5)
            assert m.param_value == pytest.approx(sim.vehicle.hover_thrust_norm, rel=1e-6)
            assert m.param_type == 9
            # an int parameter is sent bytewise, as PX4 does
            c.send(c.mav.param_request_read_encode(1, 1, b"COM_OBL_RC_ACT", -1))
            await c.flush()
            m = await c.wait(pv("COM_OBL_RC_ACT"), 5)
            assert m.param_type == 6 and struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 0
            # set, then a rejected NaN and out-of-range value leave it unchanged
            c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, 9))
            await c.flush()
            m = await c.wait(pv("COM_OF_LOSS_T"), 5)
            assert m.param_value == pytest.approx(0.5) and sim.params["COM_OF_LOSS_T"] == pytest.approx(0.5)
            for bad in (NAN, -3.0):
                c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", bad, 9))
                await c.flush()
                m = await c.wait(pv("COM_OF_LOSS_T"), 5)
                assert m.param_value == pytest.approx(0.5)
            # inner-loop gains are parameters and reach the inner loop
            c.send(c.mav.param_set_encode(1, 1, b"MC_ROLL_P", 5.0, 9))
            await c.flush()
            await c.wait(pv("MC_ROLL_P"), 5)
            assert sim.inner.gains.MC_ROLL_P == 5.0
            # the whole list
            start = len(c.messages)
            c.send(c.mav.param_request_list_encode(1, 1))
            await c.flush()
            first = await c.wait(lambda m: m.get_type() == "PARAM_VALUE", 5, start)
            n = first.param_count
            await c.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == n - 1, 5, start)
            got = {m.param_id for m in c.messages[start:] if m.get_type() == "PARAM_VALUE"}
            assert len(got) == n == len(sim.params)
            assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "MC_ROLLRATE_P"} <= got

    run_async(main(), 60)


@pytest.mark.parametrize("kind", LINKS)
def test_px4_answers_and_offboard_rules(kind, run_async, pty_pair, mav_client) -> None:
    async def main() -> None:
        async with session(kind, pty_pair, mav_client) as (sim, c):
            await c.wait(is_type("HEARTBEAT"), 5)
            # disarmed: OFFBOARD may be chosen without setpoints
            assert (await c.command(176, 1, 6)).result == 0
            hb = await c.wait(is_type("HEARTBEAT"), 5, start=0)
            hb = await c.wait(lambda m: is_type("HEARTBEAT")(m) and m.custom_mode == OFFBOARD, 5, start=0)
            # arming in OFFBOARD without a setpoint stream: TEMPORARILY_REJECTED + STATUSTEXT
            start = len(c.messages)
            assert (await c.command(400, 1)).result == 1
            txt = await c.wait(is_type("STATUSTEXT"), 5, start)
            assert "Arming denied" in txt.text
            assert not sim.armed
            # Hold, arm: accepted; heartbeat says armed
            assert (await c.command(176, 1, 4, 3)).result == 0
            assert (await c.command(400, 1)).result == 0
            hb = await c.wait(lambda m: is_type("HEARTBEAT")(m) and m.base_mode & 128, 5, start=0)
            assert hb.custom_mode == HOLD
            # armed, no stream: OFFBOARD answered ACCEPTED then TEMPORARILY_REJECTED, mode stays Hold
            start = len(c.messages)
            first = await c.command(176, 1 | 128, 6)
            second = await c.wait(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 5, c.messages.index(first) + 1
            )
            assert (first.result, second.result) == (0, 1)
            assert sim.flight_mode == "HOLD"
            # unsupported command, NaN params, wrong target: UNSUPPORTED / DENIED / silence
            assert (await c.command(31000)).result == 3
            assert (await c.command(400, NAN)).result == 2
            assert (await c.command(176, 1, 1)).result == 1  # MANUAL without RC
            c.send(c.mav.command_long_encode(42, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))  # another system
            ack = await c.command(400, 0)  # the next ACK is for our disarm, not for system 42's
            assert ack.result == 0 and not sim.armed
            assert [a.target_system for a in c.messages if a.get_type() == "COMMAND_ACK"].count(42) == 0

    run_async(main(), 60)


async def _hover_client(sim, c, stop_after_s: float, z_target_m: float = 2.0):
    """Stream attitude setpoints paced by ATTITUDE_QUATERNION (50 Hz sim), arm in OFFBOARD,
    climb to z_target_m with the load, and return the sim time of the last setpoint."""
    assert (await c.command(176, 1, 6)).result == 0
    armed = False
    t_first = None
    while True:
        m = await c.wait(is_type("ATTITUDE_QUATERNION"), 5)
        lp = c.latest.get(("LOCAL_POSITION_NED", 1))
        z, vz = (-lp.z, -lp.vz) if lp is not None else (0.0, 0.0)
        thrust = min(0.7, max(0.2, 0.41 + 0.12 * (z_target_m - z) - 0.12 * vz)) if armed else 0.0
        c.attitude_target(m.time_boot_ms, Q_LEVEL_EAST, thrust)
        await c.flush()
        t_first = sim.t_s if t_first is None else t_first
        if not armed and sim.t_s - t_first > 1.1:
            assert (await c.command(400, 1)).result == 0
            armed = True
        if armed and sim.t_s - t_first > stop_after_s:
            return sim.commander.last_sp_t


@pytest.mark.parametrize("kind", LINKS)
def test_offboard_climb_then_loss_failsafe_position_descends_and_lands(kind, run_async, pty_pair,
                                                                      mav_client) -> None:
    # as the real PX4 SITL did (docs/px4_fidelity.md): POSCTL after COM_OF_LOSS_T and, with no
    # manual control, a descent at once (PX4: ~0.75 m/s) down to the ground, still armed
    async def main() -> None:
        async with session(kind, pty_pair, mav_client) as (sim, c):
            await c.wait(is_type("HEARTBEAT"), 5)
            t_stop = await _hover_client(sim, c, stop_after_s=6.0)
            s = sim.plant.state
            assert sim.flight_mode == "OFFBOARD" and sim.armed
            assert s.uav_pos_enu_m[2] > 1.5 and not s.load_on_ground and s.cable_taut  # climbed with the load
            loss_t = sim.params["COM_OF_LOSS_T"]
            await sim.wait_for(lambda s: s.flight_mode != "OFFBOARD", timeout_s=10)
            t_fs = next(t for t, e in sim.commander.events if "offboard loss" in e)
            last_sent_s = t_stop
            t_stop = sim.commander.last_sp_t  # the last setpoint the sim processed (none sent since)
            assert last_sent_s <= t_stop < last_sent_s + 0.1
            assert t_stop + loss_t - 1e-9 <= t_fs <= t_stop + loss_t + 0.02  # after COM_OF_LOSS_T, not before
            assert sim.flight_mode == "POSCTL" and sim.commander.descending
            txt = await c.wait(
                lambda m: is_type("STATUSTEXT")(m) and "Failsafe activated" in m.text, 5, start=0
            )
            assert txt.severity <= 2
            await c.wait(lambda m: is_type("HEARTBEAT")(m) and m.custom_mode == POSCTL, 5, start=0)
            # descends at MPC_LAND_SPEED from the start (no hold phase) and lands
            vz: list[float] = []
            await sim.wait_for(
                lambda s: vz.append(s.plant.state.uav_vel_enu_m_s[2]) or s.plant.state.uav_on_ground,
                timeout_s=20,
            )
            t_ground = sim.plant.state.t_s
            v_land = sim.params["MPC_LAND_SPEED"]
            assert min(vz) > -1.3 * v_land  # not faster than the land speed (PX4: 0.78 m/s)
            assert sorted(vz)[len(vz) // 2] < -0.5 * v_land  # mostly descending at it
            assert sim.flight_mode == "POSCTL" and sim.armed
            await sim.wait_for(lambda s: s.plant.state.t_s > t_ground + 3.0, timeout_s=10)
            assert sim.armed  # PX4 was still armed 7 s after touchdown

    run_async(main(), 90)


def test_tcpin_link(run_async) -> None:
    """tcpin: a TCP client connects, says HEARTBEAT, and gets the PX4 heartbeat and ACKs (a byte stream)."""
    import asyncio

    from pymavlink.dialects.v20 import common as mavlink

    async def main() -> None:
        async with SitlServer(SitlConfig(connect="tcpin://127.0.0.1:0", speed=4.0)) as sim:
            reader, writer = await asyncio.open_connection("127.0.0.1", sim.local_address[1])
            out: list[bytes] = []
            mav = mavlink.MAVLink(type("S", (), {"write": lambda _s, b: out.append(bytes(b))})(), 255, 190)
            parser = mavlink.MAVLink(None)
            mav.heartbeat_send(6, 8, 0, 0, 0)
            mav.command_long_send(1, 1, 512, 0, 148, *[NAN] * 6)
            writer.write(b"".join(out))
            await writer.drain()
            seen: set[str] = set()
            async with asyncio.timeout(10):
                while not {"HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= seen:
                    for m in parser.parse_buffer(await reader.read(4096)) or []:
                        seen.add(m.get_type())
            writer.close()

    run_async(main(), 30)
