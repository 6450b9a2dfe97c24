"""The PX4-like MAVLink server of `sitl-sim`: an asyncio shell around the physics core.

`SitlServer(config)` is an async context manager. Inside, one task runs the clock (real time,
``speed`` × real time, or lockstep — docs/lockstep.md): each tick it handles the MAVLink
messages that arrived (commander, params, setpoints), advances the plant through the PX4-like
inner loop, runs the failsafe logic and sends the telemetry that is due. Everything inside is
ENU/FLU; NED/FRD appears only in `sitl_sim.wire`, via `companion.algebra.frames`.
Wire conventions (identity, the load's ODOMETRY component, frames) are in docs/sitl.md.

The server builds and wires the parts of `sitl_sim.shell` (intake, outbox, STATUSTEXT,
dispatch, PARAM protocol, telemetry schedule, vehicle control) with `sitl_sim.clock` and
`sitl_sim.commands`; what stays here is one tick (physics and vehicle logic), the public API
and the waiters of `wait_for`. Logging only; never prints.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.link.transport import Transport, TransportClosed, open_transport
from sitl_sim.clock import Clock, ClockHooks
from sitl_sim.commands import CommandHandler, CommandHooks
from sitl_sim.config import SitlConfig
from sitl_sim.errors import SitlConfigError
from sitl_sim.plant.faults import FaultInjector, GustForce
from sitl_sim.plant.inner_loop import InnerLoopSim
from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
from sitl_sim.plant.physics import Plant, PlantState
from sitl_sim.plant.scenario import default_scenario
from sitl_sim.px4.battery import Battery
from sitl_sim.px4.commander import SEV_INFO, Commander, Decision, Mode, ParamSpec, PositionController
from sitl_sim.shell.dispatch import Dispatcher
from sitl_sim.shell.intake import Intake
from sitl_sim.shell.outbox import Outbox, refresh_signing_clock, sign_outgoing
from sitl_sim.shell.param_protocol import ParamProtocol, gains_from_params, simulator_param_specs
from sitl_sim.shell.shared import WireCounters
from sitl_sim.shell.statustext import StatusTexts
from sitl_sim.shell.telemetry_schedule import TelemetrySchedule
from sitl_sim.shell.vehicle_control import VehicleControl
from sitl_sim.wire.fastpack import Writer
from sitl_sim.wire.params import ParamTable
from sitl_sim.wire.telemetry import Telemetry

__all__ = ["SitlConfig", "SitlServer"]  # SitlConfig lives in sitl_sim.config

log = logging.getLogger(__name__)


class SitlServer:
    """The bundled PX4 stand-in. ``async with SitlServer(cfg) as sim:`` (see docs/sitl.md)."""

    def __init__(self, config: SitlConfig | None = None, transport: Transport | None = None) -> None:
        self.config = cfg = config or SitlConfig()
        self.vehicle = cfg.vehicle or load_vehicle(DEFAULT_VEHICLE_PATH)
        self.scenario = cfg.scenario or default_scenario(self.vehicle.cable_length_m)
        self._given_transport = transport
        self.transport: Transport | None = transport
        self.plant = Plant(self.vehicle, dt_s=cfg.physics_dt_s, rng=np.random.default_rng(cfg.seed))
        sc = self.scenario
        self.plant.set_state(
            uav_pos_enu_m=sc.uav_pos_enu_m, load_pos_enu_m=sc.load_pos_enu_m, uav_quat_wxyz=sc.uav_quat_wxyz
        )
        self.faults = FaultInjector(cfg.faults)
        # the gust force is installed only when there are gusts (it costs a call per physics step)
        self.faults.on_gusts = lambda: self.plant.set_disturbance(GustForce(self.faults))
        if self.faults.gusts:
            self.faults.on_gusts()
        link_rng = np.random.default_rng([cfg.seed, 1])  # loss and tx latency, both directions
        rx_link_rng = np.random.default_rng([cfg.seed, 3])  # incoming latency/jitter
        noise_rng = np.random.default_rng([cfg.seed, 2])  # the load's position noise
        # parameters
        self.param_specs: dict[str, ParamSpec] = simulator_param_specs(
            self.vehicle.hover_thrust_norm,
            lockstep=cfg.lockstep,
            lockstep_rate_hz=cfg.lockstep_rate_hz,
            load_compid=cfg.load_compid,
        )
        self.param_table = ParamTable(self.param_specs, cfg.params)
        self.params: dict[str, float] = self.param_table.values
        self.inner = InnerLoopSim(self.plant, gains_from_params(self.params))
        self.commander = Commander(self.params)
        self.posctl = PositionController(self.vehicle.g_m_s2, self.params)
        # clock
        self.tick_s = 1.0 / cfg.lockstep_rate_hz if cfg.lockstep else 1.0 / cfg.tick_hz
        self._k = 0  # ticks done
        self.lockstep_timeouts = 0
        self.lockstep_timeout_s = cfg.lockstep_timeout_s  # may be changed while running
        self.free_running = False
        self.overruns = 0
        epoch_us = 1_800_000_000_000_000 if cfg.lockstep else int(time.time() * 1e6)
        # MAVLink out: one sender per component, both into the outbox
        self.counters = WireCounters()
        self.outbox = Outbox(self, self.faults, link_rng, self.counters, lambda: self.transport)
        self._mav = mavlink.MAVLink(Writer(self.outbox.out), srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self._mav_load = mavlink.MAVLink(
            Writer(self.outbox.out), srcSystem=cfg.sysid, srcComponent=cfg.load_compid
        )
        self.telemetry = Telemetry(self._mav, self._mav_load, self.scenario, self.vehicle.g_m_s2, epoch_us)
        if cfg.signing_key is not None:
            sign_outgoing((self._mav, self._mav_load), cfg.signing_key)
        # MAVLink in
        self.intake = Intake(
            self,
            self.faults,
            link_rng,
            rx_link_rng,
            self.counters,
            sysid=cfg.sysid,
            compid=cfg.compid,
            lockstep=cfg.lockstep,
            signing_key=cfg.signing_key,
        )
        # HOME_POSITION: the local origin until the first arming, then where the vehicle armed
        self.home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.battery = Battery(cfg.battery_capacity_mah)
        self._state: PlantState = self.plant.state
        self.texts = StatusTexts(self, self._mav, cfg.statustext_gcs_only)
        self.vehicle_control = VehicleControl(
            self.plant, self.inner, self.commander, self.posctl, self.params, self.vehicle.g_m_s2,
            lambda: self._state,
        )  # fmt: skip
        self.schedule = TelemetrySchedule(self, self.telemetry, self.outbox, noise_rng)
        self._waiters: list[tuple[Callable[[SitlServer], bool], asyncio.Future[None]]] = []
        self._task: asyncio.Task[None] | None = None
        self._stopping = False
        sched, intake = self.schedule, self.intake
        self._clock = Clock(
            self,
            ClockHooks(
                stopping=lambda: self._stopping,
                ticks=lambda: self._k,
                pending=intake.pending,
                drain_transport=self._drain_transport,
                release_rx_delayed=intake.release_rx_delayed,
                process_pending=self._process_pending,
                parse=intake.parse,
                handle=self._handle,
                tick=self._tick,
                step=self._step_physics_and_logic,
                emit_lockstep_burst=lambda: sched.emit(lockstep=True),
                repeat_heartbeat=sched.repeat_heartbeat,
                flush_tx=self.outbox.flush,
            ),
        )
        self._commands = CommandHandler(
            self,
            CommandHooks(
                state=lambda: self._state,
                apply=self._apply,
                set_interval=sched.set_interval,
                send_one=sched.send_one,
                send_home=sched.home,
                send_load_odometry=sched.load_odometry,
                send_autopilot_version=sched.autopilot_version,
            ),
            self._mav,
            self._mav_load,
        )
        self.param_protocol = ParamProtocol(
            self.param_table, self._mav, self.texts.warn_refused, self._gains_changed
        )
        self.dispatcher = Dispatcher(
            time=self,
            sysid=cfg.sysid,
            compid=cfg.compid,
            load_compid=cfg.load_compid,
            mav=self._mav,
            counters=self.counters,
            commander=self.commander,
            params=self.params,
            vehicle=self.vehicle_control,
            commands=self._commands,
            param_protocol=self.param_protocol,
            texts=self.texts,
            release_stamp=lambda: self._clock.release_stamp,
        )

    # ======================================================================================
    # public API
    # ======================================================================================
    @property
    def t_s(self) -> float:
        return self._k * self.tick_s

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def flight_mode(self) -> str:
        return self.commander.mode.name

    @property
    def plant_state(self) -> PlantState:
        """The plant's state at the end of the last tick."""
        return self._state

    @property
    def landed_state(self) -> int:
        return self.vehicle_control.landed_state(self._state)

    @property
    def intervals_s(self) -> dict[int, float]:
        """Telemetry message intervals by message id (0: off)."""
        return self.schedule.intervals_s

    @property
    def load_interval_s(self) -> float:
        return self.schedule.load_interval_s

    @property
    def statustexts(self) -> list[tuple[float, int, str]]:
        """Every STATUSTEXT (t_s, severity, text), sent or not (before a GCS HEARTBEAT)."""
        return self.texts.sent

    @property
    def rx_messages(self) -> int:
        return self.counters.rx_messages

    @property
    def rx_bad(self) -> int:
        return self.counters.rx_bad

    @property
    def tx_messages(self) -> int:
        return self.counters.tx_messages

    @property
    def setpoints_received(self) -> int:
        """Setpoints taken (attitude or position), for a run summary."""
        return self.counters.setpoints_received

    @property
    def signing_rejected(self) -> dict[str, int]:
        """Frames refused per verdict (unsigned, bad_signature, replay)."""
        return self.counters.signing_rejected

    @property
    def local_address(self) -> tuple[str, int]:
        t = self.transport
        addr = getattr(t, "local_address", None)
        if addr is None:
            raise AttributeError("this transport has no local address")
        host, port = addr
        return str(host), int(port)

    async def __aenter__(self) -> SitlServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def start(self) -> None:
        if self.transport is None:
            self.transport = await open_transport(self.config.connect)
        datagram = self.transport.kind in ("udpin", "udpout", "memory")
        self.intake.datagram = datagram
        self.outbox.set_datagram(datagram)
        self._task = asyncio.create_task(self._run(), name="sitl-sim clock")

    async def stop(self) -> None:
        self._stopping = True
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
            except Exception:  # pragma: no cover - reported by run_forever
                log.exception("sitl-sim loop failed")
        for _, fut in self._waiters:
            if not fut.done():
                fut.cancel()
        self._waiters.clear()
        if self.transport is not None and self._given_transport is None:
            self.transport.close()

    async def run_forever(self) -> None:
        """Wait for the clock task (for the CLI); re-raises if it failed."""
        assert self._task is not None
        await self._task

    async def wait_for(self, predicate: Callable[[SitlServer], bool], timeout_s: float) -> None:
        """Wait (wall time ≤ timeout_s) until predicate(sim) is true; checked after every tick."""
        if predicate(self):
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append((predicate, fut))
        try:
            async with asyncio.timeout(timeout_s):
                await fut
        finally:
            self._waiters = [(p, f) for p, f in self._waiters if f is not fut]

    async def run_until(self, t_s: float, timeout_s: float) -> None:
        await self.wait_for(lambda s: s.t_s >= t_s - 1e-9, timeout_s)

    def set_mode_as_other_client(self, mode: Mode | str) -> list[int]:
        """Change the flight mode as another client would: a GCS sending DO_SET_MODE, or the
        pilot's RC mode switch. The PX4 rules apply (e.g. OFFBOARD needs a setpoint stream when
        armed; Manual/Altitude/Mission/Return are refused: no RC, no mission); the STATUSTEXTs and
        the immediate HEARTBEAT go out as for a MAVLink command, but no COMMAND_ACK (nobody on
        this link asked). ``mode`` is a `Mode` or its name (``"HOLD"``, ``"POSCTL"``, ``"LAND"``,
        ...). Returns the MAV_RESULT codes PX4 would have acknowledged with, e.g. ``[0]``.
        Call it from the event loop that runs the simulator (between ticks)."""
        if isinstance(mode, str):
            try:
                mode = Mode[mode.strip().upper()]
            except KeyError:
                raise SitlConfigError(
                    f"mode: unknown flight mode {mode!r} (one of {', '.join(m.name for m in Mode)})"
                ) from None
        d = self.commander.request_mode(self.t_s, mode)
        self._apply(d)
        self.outbox.flush()
        return list(d.acks)

    # ======================================================================================
    # one tick
    # ======================================================================================
    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self.schedule.heartbeat()
            self.schedule.home()
            self.outbox.flush()
            if self.config.lockstep:
                assert self.transport is not None  # start() opened it
                await self._clock.run_lockstep(loop, self.transport)
            else:
                await self._clock.run_realtime(loop, self.config.speed)
        except TransportClosed:
            log.info("sitl-sim: transport closed, stopping")

    def _drain_transport(self) -> None:
        assert self.transport is not None  # start() opened it
        self.intake.drain(self.transport)

    def _handle(self, m: Any) -> bool:
        return self.dispatcher.handle(m)

    def _process_pending(self, limit: int) -> None:
        self.intake.process_pending(limit, self.dispatcher.handle)

    def _tick(self) -> None:
        self._step_physics_and_logic()
        self.schedule.emit(lockstep=False)

    def _step_physics_and_logic(self) -> None:
        if self.config.signing_key is not None:
            refresh_signing_clock((self._mav, self._mav_load))
        h = self.tick_s
        t = self.t_s
        for text in self.faults.apply_vehicle_faults(t, self.plant):
            self.texts.send(2, text)
        self.vehicle_control.control(h)
        self._k += 1
        self._state = s = self.plant.state
        self.battery.step(h, s.rotor_thrust_n)
        t = self.t_s
        landed = s.uav_on_ground
        in_air = (not s.uav_on_ground) and s.uav_pos_enu_m[2] > 0.05
        self._apply(self.commander.update(t, landed=landed, in_air=in_air, battery_ok=self.battery.ok))
        self.vehicle_control.check_mode_entry()
        if self.vehicle_control.takeoff_done(s):
            self._apply(self.commander.request_mode(t, Mode.HOLD))
            self.texts.send(SEV_INFO, "Takeoff complete")
        self.schedule.record_load(t, s, self.tick_s)
        self.outbox.flush_delayed()
        if self._waiters:
            for pred, fut in self._waiters:
                if not fut.done():
                    try:
                        if pred(self):
                            fut.set_result(None)
                    except Exception as exc:  # a broken predicate fails its waiter, not the sim
                        fut.set_exception(exc)

    def _apply(self, d: Decision, m: Any = None, command: int = 0) -> None:
        """A commander decision: its STATUSTEXTs, the HEARTBEAT on a change, the ACKs to ``m``."""
        for sev, text in d.texts:
            self.texts.send(sev, text)
        if d.heartbeat:
            self.vehicle_control.check_mode_entry()
            self.schedule.heartbeat()
        if m is not None:
            for r in d.acks:
                self._commands.ack(m, command, r)

    def _gains_changed(self) -> None:
        self.inner.gains = gains_from_params(self.params)
