"""MAVSDK 4.x accepts sitl-sim as a PX4: connect, discover, read telemetry and a parameter, arm,
stream set_attitude, offboard.start(), climb with the load, offboard.stop() → Hold.

Real time (MAVSDK's own timers are wall-clock); every wait is a condition with a bound."""

from __future__ import annotations

import math

import pytest

from sitl_sim.server import SitlConfig, SitlServer

mavsdk = pytest.importorskip("mavsdk")
pytestmark = pytest.mark.mavsdk

Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))


async def _until(sim, pred, timeout_s: float, step_s: float = 0.05) -> None:
    """Poll an async predicate once per `step_s` of sim time, for at most timeout_s wall."""
    import asyncio

    async with asyncio.timeout(timeout_s):
        while not await pred():
            await sim.run_until(sim.t_s + step_s, timeout_s=timeout_s)


def test_mavsdk_accepts_it_as_px4(run_async) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

    mavsdk.log_subscribe(lambda *a: True)  # keep MAVSDK's coloured stderr out of the test output

    async def main() -> None:
        async with SitlServer(SitlConfig(connect="udpin://127.0.0.1:0", seed=2)) as sim:
            port = sim.local_address[1]
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mav:
                await mav.add_any_connection(f"udpout://127.0.0.1:{port}")
                system = await mav.first_autopilot(timeout_s=10)
                assert system is not None
                tel = TelemetryAsync(system)

                async def telemetry_ready() -> bool:
                    pv = await tel.position_velocity_ned()
                    bat = await tel.battery()
                    return abs(pv.position.east_m - 0.15) < 1e-3 and bat.remaining_percent > 0

                await _until(sim, telemetry_ready, 10)
                q = await tel.attitude_quaternion()
                assert (q.w, q.x, q.y, q.z) == pytest.approx(Q_LEVEL_EAST, abs=1e-5)
                assert not await tel.armed()
                assert await tel.flight_mode() == FlightMode.HOLD
                assert await tel.landed_state() == LandedState.ON_GROUND
                pos = await tel.position()
                assert pos.latitude_deg == pytest.approx(47.397742, abs=1e-6)
                assert (await tel.battery()).remaining_percent > 90
                hover = await ParamAsync(system).get_param_float("MPC_THR_HOVER")
                assert hover == pytest.approx(sim.vehicle.hover_thrust_norm, rel=1e-6)

                action, offboard = ActionAsync(system), OffboardAsync(system)
                await action.arm()
                assert sim.armed

                async def mavsdk_armed() -> bool:
                    return await tel.armed()

                await _until(sim, mavsdk_armed, 5)
                await offboard.set_attitude(Attitude(0.0, 0.0, 90.0, 0.0))
                t0 = sim.t_s
                await sim.run_until(t0 + 1.2, timeout_s=5)  # PX4 wants ~1 s of setpoints first
                await offboard.start()
                assert sim.flight_mode == "OFFBOARD"
                await offboard.set_attitude(Attitude(0.0, 0.0, 90.0, 0.6))
                await sim.wait_for(lambda s: s.plant.state.load_pos_enu_m[2] > 0.5, timeout_s=10)
                s = sim.plant.state
                assert s.cable_taut and s.uav_pos_enu_m[2] > s.load_pos_enu_m[2] + 0.2  # the load hangs below
                await offboard.set_attitude(Attitude(0.0, 0.0, 90.0, 0.41))

                async def in_air_offboard() -> bool:
                    return (
                        await tel.landed_state() == LandedState.IN_AIR
                        and await tel.flight_mode() == FlightMode.OFFBOARD
                    )

                await _until(sim, in_air_offboard, 5)
                await offboard.stop()

                async def holding() -> bool:
                    return await tel.flight_mode() == FlightMode.HOLD

                await _until(sim, holding, 5)
                assert sim.flight_mode == "HOLD" and sim.armed
                z0 = sim.plant.state.uav_pos_enu_m[2]
                await sim.run_until(sim.t_s + 1.0, timeout_s=5)
                assert abs(sim.plant.state.uav_pos_enu_m[2] - z0) < 0.5  # Hold holds

    run_async(main(), 90)
