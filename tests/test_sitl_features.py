"""Simulator features through the wire, driven in lockstep over the in-memory transport pair
(the same server code as UDP/serial, deterministic and fast): position setpoints, Takeoff/Land,
thrust clamp and NaN rejection with STATUSTEXT, TIMESYNC/SYSTEM_TIME/PING, the load's
ODOMETRY latency and noise, and the fault injection (loss, blackout, latency, gust, cable snap,
motor efficiency)."""

from __future__ import annotations

import contextlib
import math

import pytest

from companion.algebra.frames import enu_to_ned
from companion.link.transport import memory_pair
from sitl_sim.plant.faults import FaultConfig, Gust
from sitl_sim.server import SitlConfig, SitlServer

Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
NAN = float("nan")


@contextlib.asynccontextmanager
async def lockstep(mav_client, lockstep_timeout_s: float = 5.0, **cfg):
    a, b = memory_pair()
    sim = SitlServer(
        SitlConfig(connect="udpin://127.0.0.1:0", lockstep=True, lockstep_timeout_s=lockstep_timeout_s,
                   seed=4, **cfg),
        transport=a,
    )
    async with sim, mav_client(b) as c:  # the client's HEARTBEAT starts the clock
        yield sim, c


async def periods(c, n: int, setpoint, start: int | None = None) -> int:
    """Answer the next n bursts (continuing after the last burst answered); setpoint(k, msg)
    sends the period's setpoint for the burst's SYSTEM_TIME. Returns the message cursor."""
    i = getattr(c, "burst_cursor", 0)
    for k in range(n):
        st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start=i)
        i = c.messages.index(st, i) + 1
        c.burst_cursor = i
        setpoint(k, st)
        await c.flush()
    return i


def att(c, thrust=0.0, q=Q_LEVEL_EAST, mask=7):
    return lambda k, st: c.attitude_target(st.time_boot_ms, q, thrust, mask)


async def arm_offboard(c, sim) -> int:
    i = await periods(c, 110, att(c))  # 1.1 s of setpoints
    assert (await c.command(176, 1, 6)).result == 0
    assert (await c.command(400, 1)).result == 0
    assert sim.armed and sim.flight_mode == "OFFBOARD"
    return i


def test_position_setpoints_fly_to_a_point(run_async, mav_client) -> None:
    async def main() -> None:
        # 10 s of flight on the simulator's clock: no wall-clock fallback to real time while
        # the (possibly descheduled) test answers the bursts, so the flight is the same at any load
        async with lockstep(mav_client, lockstep_timeout_s=60.0) as (sim, c):
            await arm_offboard(c, sim)
            target_enu = (0.5, -0.4, 1.5)
            x, y, z = enu_to_ned(target_enu)

            def pos(k, st):
                c.send(
                    c.mav.set_position_target_local_ned_encode(
                        st.time_boot_ms, 1, 1, 1, 0b110111111000, x, y, z, 0, 0, 0, 0, 0, 0, math.pi / 2, 0
                    )
                )

            await periods(c, 1000, pos)
            s = sim.plant.state
            assert s.uav_pos_enu_m == pytest.approx(target_enu, abs=0.1)  # hovering with the load
            assert not s.load_on_ground and s.cable_taut
            yaw_enu = math.atan2(
                2 * (s.uav_quat_wxyz[0] * s.uav_quat_wxyz[3]), 1 - 2 * s.uav_quat_wxyz[3] ** 2
            )
            assert yaw_enu == pytest.approx(0.0, abs=0.05)  # NED yaw 90° = facing east
            assert sim.lockstep_timeouts == 0

    run_async(main(), 120)


def test_takeoff_then_land_command(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep(mav_client, params={"MIS_TAKEOFF_ALT": 1.5}) as (sim, c):
            await periods(c, 5, att(c))
            assert (await c.command(400, 1)).result == 0  # armed in Hold on the ground: idle
            assert (await c.command(22)).result == 0
            assert sim.flight_mode == "TAKEOFF"
            i = await periods(c, 700, att(c))
            assert sim.flight_mode == "HOLD"
            assert sim.plant.state.uav_pos_enu_m[2] == pytest.approx(1.5, abs=0.2)
            assert any("Takeoff complete" in t for _, _, t in sim.statustexts)
            assert (await c.command(21)).result == 0
            await periods(c, 1200, att(c), start=i)
            assert sim.plant.state.uav_on_ground
            assert not sim.armed  # auto-disarm after landing

    run_async(main(), 120)


def test_thrust_clamp_nan_and_type_mask(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep(mav_client) as (sim, c):
            await arm_offboard(c, sim)
            start = len(c.messages)
            await periods(c, 3, att(c, thrust=1.7))
            assert sim.vehicle_control.setpoint.thrust_norm == 1.0
            await c.wait(lambda m: m.get_type() == "STATUSTEXT" and "clamped" in m.text, 5, start)
            await periods(c, 3, att(c, thrust=NAN))
            assert sim.vehicle_control.setpoint.thrust_norm == 1.0  # the NaN setpoint was rejected
            await c.wait(lambda m: m.get_type() == "STATUSTEXT" and "NaN" in m.text, 5, start)
            # rates only (mask 128): body rates in FRD reach the inner loop as FLU
            await periods(
                c,
                2,
                lambda k, st: c.attitude_target(st.time_boot_ms, (1, 0, 0, 0), 0.5, 128, (0.1, 0.2, 0.3)),
            )
            sp = sim.vehicle_control.setpoint
            assert sp.kind == "rates" and sp.rates_flu == pytest.approx((0.1, -0.2, -0.3))
            # attitude + rates (mask 0): the rates are ignored, as PX4 does
            await periods(
                c, 2, lambda k, st: c.attitude_target(st.time_boot_ms, Q_LEVEL_EAST, 0.5, 0, (0.1, 0.2, 0.3))
            )
            sp = sim.vehicle_control.setpoint
            assert sp.kind == "att" and sp.rates_flu == (0.0, 0.0, 0.0)
            # ...unless the non-PX4 SIM_ATT_RATE_FF = 1 asks for them as feed-forward
            sim.params["SIM_ATT_RATE_FF"] = 1.0
            await periods(
                c, 2, lambda k, st: c.attitude_target(st.time_boot_ms, Q_LEVEL_EAST, 0.5, 0, (0.1, 0.2, 0.3))
            )
            sp = sim.vehicle_control.setpoint
            assert sp.kind == "att" and sp.rates_flu == pytest.approx((0.1, -0.2, -0.3))
            assert sim.armed and sim.flight_mode == "OFFBOARD"

    run_async(main(), 60)


def test_timesync_ping_and_long_statustext(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep(mav_client) as (sim, c):
            await periods(c, 50, att(c))
            start = len(c.messages)
            c.send(c.mav.timesync_encode(0, 123456789))
            c.send(c.mav.ping_encode(42, 7, 0, 0))
            await c.flush()
            ts = await c.wait(lambda m: m.get_type() == "TIMESYNC", 5, start)
            assert ts.ts1 == 123456789 and ts.tc1 == round(sim.t_s * 1e9)
            ping = await c.wait(lambda m: m.get_type() == "PING", 5, start)
            assert (ping.seq, ping.time_usec, ping.target_system) == (7, 42, 255)
            st = await c.wait(lambda m: m.get_type() == "SYSTEM_TIME", 5, start)
            assert st.time_unix_usec - st.time_boot_ms * 1000 == sim.telemetry.epoch_us
            start = len(c.messages)
            sim.texts.send(6, "x" * 120)
            sim.outbox.flush()
            await c.wait(lambda m: m.get_type() == "STATUSTEXT" and m.chunk_seq == 2, 5, start)
            chunks = [m for m in c.messages[start:] if m.get_type() == "STATUSTEXT"]
            assert [m.chunk_seq for m in chunks] == [0, 1, 2] and len({m.id for m in chunks}) == 1
            assert "".join(m.text for m in chunks) == "x" * 120

    run_async(main(), 60)


def test_load_odometry_latency_and_noise(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep(mav_client, load_latency_s=0.05, load_noise_m=0.01) as (_sim, c):
            await periods(c, 30, att(c))
            odo = [m for m in c.messages if m.get_type() == "ODOMETRY" and m.get_srcComponent() == 197]
            st = [m for m in c.messages if m.get_type() == "SYSTEM_TIME"]
            last = odo[-1]
            assert last.time_usec == st[-1].time_boot_ms * 1000 - 50_000  # measured 50 ms earlier
            xs = [m.x for m in odo]
            assert 0.002 < float(__import__("numpy").std(xs)) < 0.03  # noisy around the true 0

    run_async(main(), 60)


def test_faults_snap_gust_motor_and_link(run_async, mav_client) -> None:
    async def main() -> None:
        faults = FaultConfig(
            cable_snap_t_s=3.0, gusts=(Gust(1.5, 0.5, (3.0, 0.0, 0.0)),), blackout_s=(2.0, 2.5)
        )
        async with lockstep(mav_client, faults=faults) as (sim, c):
            i = await arm_offboard(c, sim)
            await periods(c, 90, att(c, thrust=0.6), start=i)  # climbing; the gust pushes east
            s = sim.plant.state
            assert s.uav_vel_enu_m_s[0] > 0.3
            # blackout 2.0..2.5 s: nothing arrives, so the lockstep clock falls back to real time
            sim.lockstep_timeout_s = 0.05
            await sim.run_until(2.6, timeout_s=10)
            stamps = [m.time_boot_ms for m in c.messages if m.get_type() == "SYSTEM_TIME"]
            assert not any(2000 <= t < 2500 for t in stamps)
            assert sim.faults.dropped_out > 0
            await sim.run_until(3.1, timeout_s=10)
            assert sim.plant.state.cable_cut and sim.faults.cable_cut
            assert any("cable snapped" in t for _, _, t in sim.statustexts)
            sim.faults.set_motor_efficiency(0, 0.5)
            await sim.run_until(3.2, timeout_s=10)
            assert sim.plant._eta[0] == 0.5
            # a gust added at run time reaches the plant's disturbance input
            t = sim.t_s
            sim.faults.add_gust(t, 1.0, (0.0, 5.0, 0.0))
            f = sim.plant.disturbance.sample(t + 0.5, 0.001, None).force_enu_n
            assert f == pytest.approx((0.0, 5.0, 0.0))

    run_async(main(), 60)


def test_packet_loss_and_latency_on_telemetry(run_async, mav_client) -> None:
    async def main() -> None:
        async with lockstep(mav_client, faults=FaultConfig(latency_ms=30.0)) as (sim, c):
            await periods(c, 40, att(c))
            # with 30 ms latency, what arrives before the marker of period k is the state of k-3
            for idx, m in enumerate(c.messages):
                if m.get_type() == "SYSTEM_TIME" and m.time_boot_ms >= 100:
                    prev = [p for p in c.messages[:idx] if p.get_type() == "ATTITUDE_QUATERNION"]
                    assert prev[-1].time_boot_ms == m.time_boot_ms - 30
            sim.faults.set_latency(0.0)
            sim.faults.set_packet_loss(0.3)
            sim.lockstep_timeout_s = 0.05
            n0 = len(c.messages)
            t0 = sim.t_s
            await sim.run_until(t0 + 1.0, timeout_s=20)
            n_aq = sum(1 for m in c.messages[n0:] if m.get_type() == "ATTITUDE_QUATERNION")
            assert 0.55 * 100 < n_aq < 0.85 * 100  # ~70 % of one per 10 ms period arrive

    run_async(main(), 60)


def test_mode_change_as_another_client(run_async, mav_client) -> None:
    """`set_mode_as_other_client`: what a GCS or the pilot's RC switch does. PX4's rules apply,
    the HEARTBEAT shows the new mode at once, and this client gets no COMMAND_ACK."""

    async def main() -> None:
        async with lockstep(mav_client) as (sim, c):
            await arm_offboard(c, sim)
            await periods(c, 10, att(c, 0.3))
            start = len(c.messages)
            assert sim.set_mode_as_other_client("HOLD") == [0]
            assert sim.flight_mode == "HOLD"
            hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 5, start)
            assert hb.custom_mode == 0x03040000 and hb.base_mode & 128  # Hold, still armed
            # no RC here: Manual is refused as by PX4, the mode stays
            assert sim.set_mode_as_other_client("manual") == [1]  # TEMPORARILY_REJECTED
            assert sim.flight_mode == "HOLD"
            assert any("Manual is currently not possible" in text for _, _, text in sim.statustexts)
            # back to OFFBOARD: the stream is alive, so it is granted
            await periods(c, 5, att(c, 0.3))
            from sitl_sim.px4.commander import Mode

            assert sim.set_mode_as_other_client(Mode.OFFBOARD) == [0]
            assert sim.flight_mode == "OFFBOARD"
            await periods(c, 5, att(c, 0.3))
            assert not any(m.get_type() == "COMMAND_ACK" for m in c.messages[start:])
            with pytest.raises(ValueError, match="unknown flight mode"):
                sim.set_mode_as_other_client("CIRCLE")

    run_async(main(), 30)


@pytest.mark.parametrize("latency_ms", [0.0, 150.0])
def test_latency_delays_incoming_messages_in_real_time(run_async, mav_client, latency_ms: float) -> None:
    """In real time (here 5x) a latency fault delays both ways: a command's ACK comes back one
    round trip (2 x latency of sim time) after it was sent, not before."""

    async def main() -> None:
        a, b = memory_pair()
        cfg = SitlConfig(
            connect="udpin://127.0.0.1:0", speed=5.0, seed=2, faults=FaultConfig(latency_ms=latency_ms)
        )
        async with SitlServer(cfg, transport=a) as sim, mav_client(b) as c:
            await c.wait(lambda m: m.get_type() == "HEARTBEAT", 5)
            t_sent = sim.t_s
            ack = await c.command(512, 148, timeout_s=5)  # REQUEST_MESSAGE AUTOPILOT_VERSION
            t_ack = sim.t_s
            assert ack.result == 0
            rtt = t_ack - t_sent
            if latency_ms:
                assert 2 * latency_ms / 1000 - 0.01 <= rtt <= 2 * latency_ms / 1000 + 0.05
            else:
                assert rtt <= 0.03

    run_async(main(), 30)


def test_home_is_set_where_the_vehicle_arms(run_async, mav_client) -> None:
    """As PX4: HOME_POSITION moves to the arming position (announced at once); the local origin
    (LOCAL_POSITION_NED) does not move."""

    async def main() -> None:
        async with lockstep(mav_client) as (sim, c):
            first = await c.wait(lambda m: m.get_type() == "HOME_POSITION", 5, start=0)
            assert (first.x, first.y, first.z) == (0.0, 0.0, 0.0)
            start = len(c.messages)
            uav0 = sim.plant.state.uav_pos_enu_m
            assert math.hypot(uav0[0], uav0[1]) > 0.1  # the scenario does not arm at the origin
            await arm_offboard(c, sim)
            home = await c.wait(lambda m: m.get_type() == "HOME_POSITION", 5, start=start)
            n, e, d = enu_to_ned(sim.home_enu_m)
            assert sim.home_enu_m == pytest.approx(uav0, abs=1e-3)
            assert (home.x, home.y, home.z) == pytest.approx((n, e, d), abs=1e-4)
            # east of the origin by uav0[0] metres: longitude grows by that much
            dlon_m = (home.longitude - first.longitude) * 1e-7 * math.pi / 180 * 6378137.0
            dlon_m *= math.cos(math.radians(first.latitude * 1e-7))
            assert dlon_m == pytest.approx(uav0[0], abs=0.02)
            lp = c.latest[("LOCAL_POSITION_NED", 1)]  # this period's: the clock waits for us
            assert (lp.x, lp.y) == pytest.approx(enu_to_ned(sim.plant.state.uav_pos_enu_m)[:2], abs=1e-3)

    run_async(main(), 30)
