"""The PX4-like MAVLink server of `sitl-sim`: an asyncio shell around the physics core.

`SitlServer(config)` is an async context manager. Inside, one task runs the clock (real time,
``speed`` × real time, or lockstep — docs/lockstep.md): each tick it handles the MAVLink
messages that arrived (commander, params, setpoints), advances the plant through the PX4-like
inner loop, runs the failsafe logic and sends the telemetry that is due. Everything inside is
ENU/FLU; NED/FRD appears only in the encode/decode helpers here, via `companion.algebra.frames`.
Wire conventions (identity, the load's ODOMETRY component, frames) are in docs/sitl.md.
Logging only; never prints.
"""

from __future__ import annotations

import asyncio
import heapq
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.link.signing import (
    SIG_OK,
    SIG_UNSIGNED,
    UNSIGNED_ALLOWED_MSG_IDS,
    SignatureVerifier,
    timestamp_now,
)
from companion.link.transport import Transport, TransportClosed, open_transport
from sitl_sim.clock import Clock, ClockHooks
from sitl_sim.commands import CommandHandler, CommandHooks
from sitl_sim.config import SitlConfig
from sitl_sim.errors import SitlConfigError
from sitl_sim.plant.faults import FaultInjector, GustForce
from sitl_sim.plant.inner_loop import InnerLoopGains, InnerLoopSim
from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
from sitl_sim.plant.physics import Plant, PlantState
from sitl_sim.plant.scenario import default_scenario
from sitl_sim.px4.battery import Battery
from sitl_sim.px4.commander import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    SEV_INFO,
    SEV_WARNING,
    Commander,
    Decision,
    Mode,
    ParamSpec,
    PositionController,
    commander_param_specs,
    yaw_of,
)
from sitl_sim.wire.fastpack import Writer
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
    MAV_TYPE_GCS,
    NAMED_VALUE_FLOAT,
    ODOMETRY,
    PING,
    SYS_STATUS,
    SYSTEM_TIME,
    TIMESYNC,
)
from sitl_sim.wire.params import ParamTable, param_id
from sitl_sim.wire.setpoints import Rejection, Setpoint, decode_attitude_target, decode_position_target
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
        self._link_rng = np.random.default_rng([cfg.seed, 1])
        self._rx_link_rng = np.random.default_rng([cfg.seed, 3])  # incoming latency/jitter
        self._noise_rng = np.random.default_rng([cfg.seed, 2])
        # parameters
        gains = InnerLoopGains()
        self._gain_names = set(gains.as_params())
        self.param_specs: dict[str, ParamSpec] = commander_param_specs(self.vehicle.hover_thrust_norm)
        for k, v in gains.as_params().items():
            self.param_specs[k] = ParamSpec(v, 0.0, 10000.0)
        self.param_specs["SIM_LOCKSTEP"] = ParamSpec(
            1 if cfg.lockstep else 0, 0, 1, is_int=True, read_only=True
        )
        self.param_specs["SIM_LOCKSTEP_HZ"] = ParamSpec(
            cfg.lockstep_rate_hz if cfg.lockstep else 0.0, 0, 1e4, read_only=True
        )
        self.param_specs["SIM_ATT_RATE_FF"] = ParamSpec(0, 0, 1, is_int=True)
        self.param_specs["SIM_LOAD_COMPID"] = ParamSpec(cfg.load_compid, 1, 255, is_int=True, read_only=True)
        self.param_table = ParamTable(self.param_specs, cfg.params)
        self.params: dict[str, float] = self.param_table.values
        self._param_names = self.param_table.names
        self.inner = InnerLoopSim(self.plant, self._gains_from_params())
        self.commander = Commander(self.params)
        self.posctl = PositionController(self.vehicle.g_m_s2, self.params)
        # clock
        self.tick_s = 1.0 / cfg.lockstep_rate_hz if cfg.lockstep else 1.0 / cfg.tick_hz
        self._k = 0  # ticks done
        self.lockstep_timeouts = 0
        self.lockstep_timeout_s = cfg.lockstep_timeout_s  # may be changed while running
        self.free_running = False
        self.overruns = 0
        self._epoch_us = 1_800_000_000_000_000 if cfg.lockstep else int(time.time() * 1e6)
        # MAVLink
        self._mav = mavlink.MAVLink(Writer(self._out), srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self._mav_load = mavlink.MAVLink(Writer(self._out), srcSystem=cfg.sysid, srcComponent=cfg.load_compid)
        self.telemetry = Telemetry(
            self._mav, self._mav_load, self.scenario, self.vehicle.g_m_s2, self._epoch_us
        )
        self._parser = mavlink.MAVLink(None, srcSystem=cfg.sysid, srcComponent=cfg.compid)
        self._parser.robust_parsing = True
        # signing (cfg.signing_key): frames refused per verdict (unsigned, bad_signature, replay)
        self._verifier: SignatureVerifier | None = None
        self.signing_rejected: dict[str, int] = {"unsigned": 0, "bad_signature": 0, "replay": 0}
        if cfg.signing_key is not None:
            for mav in (self._mav, self._mav_load):
                mav.signing.secret_key = cfg.signing_key
                mav.signing.sign_outgoing = True
                mav.signing.link_id = 0
                mav.signing.timestamp = timestamp_now()
            self._verifier = SignatureVerifier(cfg.signing_key)
        self._pending: deque[Any] = deque()
        self._delayed: list[tuple[float, int, bytes]] = []
        self._rx_delayed: list[tuple[float, int, Any]] = []  # incoming messages held by latency
        self._delay_seq = 0
        self.intervals_s: dict[int, float] = {
            m: (1.0 / r if r > 0 else 0.0) for m, r in DEFAULT_RATES_HZ.items()
        }
        self.load_interval_s = 1.0 / cfg.load_rate_hz if cfg.load_rate_hz > 0 else 0.0
        self._next_due: dict[int, float] = {}
        self._next_load_due = 0.0
        self._gcs_seen = False
        self._text_id = 0
        self._last_text_t: dict[str, float] = {}
        self.statustexts: list[tuple[float, int, str]] = []
        self.rx_messages = 0
        self.rx_bad = 0
        self.tx_messages = 0
        self.setpoints_received = 0  # setpoints taken (attitude or position), for a run summary
        # vehicle shell state
        self._sp: Setpoint | None = None
        self._last_thrust_norm = 0.0
        self._mode_seen = self.commander.mode
        self._hold_pos: tuple[float, float, float] | None = None
        # HOME_POSITION: the local origin until the first arming, then where the vehicle armed
        self.home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._hold_yaw = 0.0
        self._takeoff_z = 0.0
        self.battery = Battery(cfg.battery_capacity_mah)
        self._load_hist: deque[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = deque()
        self._state: PlantState = self.plant.state
        self._waiters: list[tuple[Callable[[SitlServer], bool], asyncio.Future[None]]] = []
        self._task: asyncio.Task[None] | None = None
        self._stopping = False
        self._started_clock = not cfg.lockstep
        self._clock = Clock(
            self,
            ClockHooks(
                stopping=lambda: self._stopping,
                ticks=lambda: self._k,
                pending=self._pending,
                drain_transport=self._drain_transport,
                release_rx_delayed=self._release_rx_delayed,
                process_pending=self._process_pending,
                parse=self._parse,
                handle=self._handle,
                tick=self._tick,
                step=self._step_physics_and_logic,
                emit_lockstep_burst=lambda: self._emit_telemetry(lockstep=True),
                repeat_heartbeat=self._repeat_heartbeat,
                flush_tx=self._flush_tx,
            ),
        )
        self._commands = CommandHandler(
            self,
            CommandHooks(
                state=lambda: self._state,
                apply=self._apply,
                set_interval=self._set_interval,
                send_one=self._send_one,
                send_home=self._send_home,
                send_load_odometry=self._send_load_odometry,
                send_autopilot_version=self._send_autopilot_version,
            ),
            self._mav,
            self._mav_load,
        )
        self._datagram = True
        self._marker = False
        self._txbuf = bytearray()
        self._tx_limit = 1200
        self._enc: dict[int, Callable[[], None]] = self._encoders()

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
    def landed_state(self) -> int:
        return self._landed_state(self._state)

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
        self._datagram = self.transport.kind in ("udpin", "udpout", "memory")
        self._tx_limit = 1200 if self._datagram else 4096
        self._enc = self._encoders()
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
        self._flush_tx()
        return list(d.acks)

    # ======================================================================================
    # clock
    # ======================================================================================
    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._send_heartbeat()
            self._send_home()
            self._flush_tx()
            if self.config.lockstep:
                assert self.transport is not None  # start() opened it
                await self._clock.run_lockstep(loop, self.transport)
            else:
                await self._clock.run_realtime(loop, self.config.speed)
        except TransportClosed:
            log.info("sitl-sim: transport closed, stopping")

    def _tick(self) -> None:
        self._step_physics_and_logic()
        self._emit_telemetry(lockstep=False)

    def _step_physics_and_logic(self) -> None:
        if self._verifier is not None:
            self._refresh_signing_clock()
        h = self.tick_s
        t = self.t_s
        for text in self.faults.apply_vehicle_faults(t, self.plant):
            self._statustext(2, text)
        self._control(h)
        self._k += 1
        self._state = s = self.plant.state
        self.battery.step(h, s.rotor_thrust_n)
        t = self.t_s
        landed = s.uav_on_ground
        in_air = (not s.uav_on_ground) and s.uav_pos_enu_m[2] > 0.05
        self._apply(self.commander.update(t, landed=landed, in_air=in_air, battery_ok=self.battery.ok))
        self._check_mode_entry()
        if (
            self.commander.mode is Mode.TAKEOFF
            and self.armed
            and self._hold_pos is not None
            and s.uav_pos_enu_m[2] >= self._takeoff_z - 0.1
        ):
            self._apply(self.commander.request_mode(t, Mode.HOLD))
            self._statustext(SEV_INFO, "Takeoff complete")
        if self.load_interval_s > 0 or self.config.lockstep:
            self._load_hist.append((t, s.load_pos_enu_m, s.load_vel_enu_m_s))
            horizon = self.config.load_latency_s + 2 * self.tick_s
            while len(self._load_hist) > 2 and self._load_hist[1][0] <= t - horizon:
                self._load_hist.popleft()
        self._flush_delayed()
        if self._waiters:
            for pred, fut in self._waiters:
                if not fut.done():
                    try:
                        if pred(self):
                            fut.set_result(None)
                    except Exception as exc:  # a broken predicate fails its waiter, not the sim
                        fut.set_exception(exc)

    # ======================================================================================
    # vehicle control
    # ======================================================================================
    def _check_mode_entry(self) -> None:
        mode = self.commander.mode
        if mode is self._mode_seen:
            return
        self._mode_seen = mode
        s = self._state
        self._hold_pos = s.uav_pos_enu_m
        self._hold_yaw = yaw_of(s.uav_quat_wxyz)
        self.posctl.reset()
        hover = self.params["MPC_THR_HOVER"]
        if self._last_thrust_norm > 0:
            # bumpless: start the vertical integrator at the thrust being flown now
            g = self.vehicle.g_m_s2
            self.posctl.preset_vertical(self._last_thrust_norm / hover * g - g)
        if mode is Mode.TAKEOFF:
            self._takeoff_z = s.uav_pos_enu_m[2] + self.params["MIS_TAKEOFF_ALT"]

    def _control(self, h: float) -> None:
        s = self._state
        n = round(h / self.plant.dt_s)
        if not self.commander.armed:
            self.inner.reset()
            self._last_thrust_norm = 0.0
            self.plant.step_rotors((0.0, 0.0, 0.0, 0.0), n)
            return
        mode = self.commander.mode
        sp = self._sp
        if mode is Mode.OFFBOARD and sp is not None:
            if sp.kind == "pos":
                pos_sp = sp.pos_enu
                yaw = sp.yaw_enu if sp.yaw_enu is not None else yaw_of(s.uav_quat_wxyz)
                q, thr = self.posctl.update(
                    s.uav_pos_enu_m, s.uav_vel_enu_m_s, pos_sp, sp.vel_enu, sp.acc_enu, yaw, h
                )
                ff = (0.0, 0.0, sp.yaw_rate or 0.0)
                self._fly_attitude(q, thr, h, ff)
            elif sp.kind == "rates" or not sp.use_att:
                self._last_thrust_norm = sp.thrust_norm
                self.inner.step_rates(sp.rates_flu, sp.thrust_norm, h)
            else:
                self._fly_attitude(sp.quat_enu_flu, sp.thrust_norm, h, sp.rates_flu)
            return
        # the autopilot's own modes: Hold / Position / Land / Takeoff (and OFFBOARD without any setpoint)
        hold = self._hold_pos or s.uav_pos_enu_m
        if mode is Mode.LAND or self.commander.descending:  # descending: failsafe, no sticks
            if s.uav_on_ground:
                self._idle(n)
                return
            q, thr = self.posctl.update(
                s.uav_pos_enu_m,
                s.uav_vel_enu_m_s,
                (hold[0], hold[1], s.uav_pos_enu_m[2]),
                (0.0, 0.0, -self.params["MPC_LAND_SPEED"]),
                (0.0, 0.0, 0.0),
                self._hold_yaw,
                h,
            )
            self._fly_attitude(q, thr, h, (0.0, 0.0, 0.0))
            return
        if mode is Mode.TAKEOFF:
            target = (hold[0], hold[1], self._takeoff_z)
        else:
            if s.uav_on_ground and not self.commander.took_off:
                self._idle(n)  # armed on the ground in Hold/Position: motors at idle, stays put
                return
            target = hold
        q, thr = self.posctl.update(
            s.uav_pos_enu_m, s.uav_vel_enu_m_s, target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self._hold_yaw, h
        )
        self._fly_attitude(q, thr, h, (0.0, 0.0, 0.0))

    def _idle(self, n: int) -> None:
        self.inner.reset()
        self._last_thrust_norm = 0.0
        self.plant.step_rotors((0.0, 0.0, 0.0, 0.0), n)

    def _fly_attitude(
        self, q: tuple[float, float, float, float], thr: float, h: float, ff: tuple[float, float, float]
    ) -> None:
        self._last_thrust_norm = thr
        self.inner.step_attitude(q, thr, h, ff)

    def _gains_from_params(self) -> InnerLoopGains:
        return InnerLoopGains.from_params({k: v for k, v in self.params.items() if k in self._gain_names})

    def _landed_state(self, s: PlantState) -> int:
        if s.uav_on_ground:
            return LANDED_ON_GROUND
        mode = self.commander.mode
        if not self.armed and s.uav_pos_enu_m[2] < 0.05:
            return LANDED_ON_GROUND
        if mode is Mode.TAKEOFF:
            return LANDED_TAKEOFF
        if mode is Mode.LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    # ======================================================================================
    # input
    # ======================================================================================
    def _drain_transport(self) -> None:
        tr = self.transport
        assert tr is not None  # start() opened it
        for _ in range(20000):
            data = tr.recv_nowait()
            if data is None:
                return
            self._parse(data)

    def _parse(self, data: bytes) -> None:
        if self.faults.drop(self.t_s, self._link_rng, incoming=True):
            return
        p = self._parser
        try:
            msgs = p.parse_buffer(data)
        except Exception:  # pymavlink may raise on pathological input even in robust mode
            msgs = None
            self.rx_bad += 1
            p.buf = bytearray()
            p.buf_index = 0
            p.expected_length = mavlink.HEADER_LEN_V1 + 2
        if self._datagram:
            # one datagram holds whole packets: never let garbage carry into the next one
            p.buf = bytearray()
            p.buf_index = 0
            p.expected_length = mavlink.HEADER_LEN_V1 + 2
        bad = 0 if msgs else int(self._datagram and bool(data))
        for m in msgs or ():
            if isinstance(m, mavlink.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                bad += 1
                continue
            if self._verifier is not None and not self._signature_accepted(m):
                continue
            if not self.config.lockstep:
                delay = self.faults.rx_delay_s(self._rx_link_rng)
                if delay > 0.0:
                    if len(self._rx_delayed) >= 100_000:  # a flood under latency: memory bounded
                        self.faults.dropped_in += 1
                        continue
                    self._delay_seq += 1
                    heapq.heappush(self._rx_delayed, (self.t_s + delay, self._delay_seq, m))
                    continue
            self._pending.append(m)
        # a datagram counts once however much garbage it held; a byte stream counts bad frames
        self.rx_bad += min(bad, 1) if self._datagram else bad
        if not self._started_clock and self._pending:
            self._started_clock = True

    def _signature_accepted(self, m: Any) -> bool:
        """PX4 with a key: signed frames must verify and rise in time per stream; unsigned ones
        are refused except the few a radio or a receiver cannot sign (RADIO_STATUS, ...)."""
        assert self._verifier is not None
        verdict = self._verifier.check(bytes(m.get_msgbuf()), m.get_srcSystem(), m.get_srcComponent())
        if verdict == SIG_OK:
            return True
        if verdict == SIG_UNSIGNED and m.get_msgId() in UNSIGNED_ALLOWED_MSG_IDS:
            return True
        self.signing_rejected["unsigned" if verdict == SIG_UNSIGNED else verdict] += 1
        return False

    def _refresh_signing_clock(self) -> None:
        """pymavlink adds 1 (10 µs) per signed frame: keep the streams on the wall clock, since a
        receiver refuses a new stream more than a minute behind its own."""
        now = timestamp_now()
        for mav in (self._mav, self._mav_load):
            if mav.signing.timestamp < now:
                mav.signing.timestamp = now

    def _release_rx_delayed(self) -> None:
        """Incoming messages whose latency (sim time) has passed join the queue, in order."""
        q = self._rx_delayed
        t = self.t_s + 1e-12
        while q and q[0][0] <= t:
            self._pending.append(heapq.heappop(q)[2])

    def _process_pending(self, limit: int) -> None:
        for _ in range(limit):
            if not self._pending:
                return
            self._handle(self._pending.popleft())
        if self._pending:
            log.debug("sitl-sim: %d messages left for the next tick (flood)", len(self._pending))

    def _targets_us(self, m: Any, allow_load: bool = False) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts not in (0, self.config.sysid):
            return False
        comps = (0, self.config.compid, self.config.load_compid) if allow_load else (0, self.config.compid)
        return tc in comps

    def _handle(self, m: Any) -> bool:
        """Handle one message; True if it releases the current lockstep period."""
        self.rx_messages += 1
        try:
            return self._dispatch(m)
        except Exception:  # a bad message must never stop the simulator
            log.exception("sitl-sim: error handling %s", m.get_type())
            self.rx_bad += 1
            return False

    def _dispatch(self, m: Any) -> bool:
        if m.get_srcSystem() == self.config.sysid and m.get_srcComponent() in (
            self.config.compid,
            self.config.load_compid,
        ):
            return False  # our own messages echoed back
        mid = m.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            return self._on_set_attitude_target(m)
        if mid == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            return self._on_set_position_target(m)
        if mid == HEARTBEAT:
            if m.type == MAV_TYPE_GCS:
                self._gcs_seen = True
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            if self._targets_us(m, allow_load=True):
                self._commands.handle(
                    m, m.command, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
                )
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            if self._targets_us(m, allow_load=True):
                self._commands.handle(
                    m, m.command, [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z]
                )
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._targets_us(m):
                for i in range(len(self._param_names)):
                    self._send_param(i)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._targets_us(m):
                self._on_param_read(m)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            if self._targets_us(m):
                self._on_param_set(m)
        elif mid == TIMESYNC:
            if m.tc1 == 0:
                self._mav.send(self._mav.timesync_encode(int(self.t_s * 1e9), m.ts1))
        elif mid == PING and m.target_system == 0 and m.target_component == 0:
            self._mav.send(self._mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()))
        return False

    # -- setpoints ------------------------------------------------------------------------
    def _reject(self, key: str, text: str) -> None:
        last = self._last_text_t.get(key)
        if last is None or self.t_s - last >= 1.0:
            self._last_text_t[key] = self.t_s
            self._statustext(SEV_WARNING, text)

    def _releases(self, m: Any) -> bool:
        stamp = self._clock.release_stamp
        return stamp is not None and m.time_boot_ms == stamp

    def _on_set_attitude_target(self, m: Any) -> bool:
        if not self._targets_us(m):
            return False
        release = self._releases(m)
        prev = self._sp
        held = prev.thrust_norm if prev is not None and prev.kind != "pos" else self._last_thrust_norm
        sp, warnings = decode_attitude_target(m, self.params["SIM_ATT_RATE_FF"] >= 1, held)
        for w in warnings:
            self._reject(w.key, w.text)
        if sp is not None:
            self._sp = sp
            self.setpoints_received += 1
            self.commander.on_setpoint(self.t_s)
        return release

    def _on_set_position_target(self, m: Any) -> bool:
        if not self._targets_us(m):
            return False
        release = self._releases(m)
        sp = decode_position_target(m)
        if isinstance(sp, Rejection):
            self._reject(sp.key, sp.text)
            return release
        if self._sp is None or self._sp.kind != "pos":
            self.posctl.reset()
        self._sp = sp
        self.setpoints_received += 1
        self.commander.on_setpoint(self.t_s)
        return release

    # -- commands -------------------------------------------------------------------------
    def _apply(self, d: Decision, m: Any = None, command: int = 0) -> None:
        for sev, text in d.texts:
            self._statustext(sev, text)
        if d.heartbeat:
            self._check_mode_entry()
            self._send_heartbeat()
        if m is not None:
            for r in d.acks:
                self._commands.ack(m, command, r)

    def _set_interval(self, interval_us: float, msg_id: int = ODOMETRY, load: bool = False) -> bool:
        if not math.isfinite(interval_us):
            return False
        if load:
            if interval_us < 0:
                self.load_interval_s = 0.0
            elif interval_us == 0:
                r = self.config.load_rate_hz
                self.load_interval_s = 1.0 / r if r > 0 else 0.0
            else:
                self.load_interval_s = interval_us / 1e6
            self._next_load_due = self.t_s
            return True
        if msg_id not in DEFAULT_RATES_HZ:
            return False
        if interval_us < 0:
            self.intervals_s[msg_id] = 0.0
        elif interval_us == 0:
            r = DEFAULT_RATES_HZ[msg_id]
            self.intervals_s[msg_id] = 1.0 / r if r > 0 else 0.0
        else:
            self.intervals_s[msg_id] = interval_us / 1e6
        self._next_due[msg_id] = self.t_s
        return True

    # -- params ---------------------------------------------------------------------------
    def _send_param(self, index: int) -> None:
        name = self._param_names[index]
        value, ptype = self.param_table.wire(name)
        self._mav.send(
            self._mav.param_value_encode(name.encode(), value, ptype, len(self._param_names), index)
        )

    def _on_param_read(self, m: Any) -> None:
        if m.param_index >= 0:
            if m.param_index < len(self._param_names):
                self._send_param(m.param_index)
            return
        name = param_id(m)
        if name in self.params:
            self._send_param(self._param_names.index(name))

    def _on_param_set(self, m: Any) -> None:
        name = param_id(m)
        spec = self.param_specs.get(name)
        if spec is None:
            self._reject(f"param:{name}", f"Parameter {name[:16]} not found")
            return
        idx = self._param_names.index(name)
        value = self.param_table.decode_set(spec, m.param_value, m.param_type)
        why = self.param_table.refusal(spec, value)
        if why is not None:
            self._reject(f"param:{name}", f"Parameter {name}: {why}")
            self._send_param(idx)
            return
        self.params[name] = value
        if name in self._gain_names:
            self.inner.gains = self._gains_from_params()
        self._send_param(idx)

    # ======================================================================================
    # output
    # ======================================================================================
    def _out(self, buf: bytes) -> None:
        t = self.t_s
        if self.faults.drop(t, self._link_rng, incoming=False):
            return
        delay = 0.0 if self._marker else self.faults.tx_delay_s(self._link_rng)
        if delay > 0.0:
            self._delay_seq += 1
            heapq.heappush(self._delayed, (t + delay, self._delay_seq, bytes(buf)))
            return
        self._send_raw(buf)

    def _send_raw(self, buf: bytes) -> None:
        """Queue one packet; packets are coalesced into datagrams of up to ~1200 bytes (PX4 also
        sends several MAVLink packets per UDP datagram) and flushed at the end of each tick, burst
        and batch of handled messages."""
        self._txbuf += buf
        self.tx_messages += 1
        if len(self._txbuf) >= self._tx_limit:
            self._flush_tx()

    def _flush_tx(self) -> None:
        tr = self.transport
        if not self._txbuf or tr is None:
            return
        data = bytes(self._txbuf)
        self._txbuf.clear()
        try:
            tr.send_nowait(data)
        except TransportClosed:
            raise
        except OSError as exc:
            log.debug("sitl-sim: send failed: %s", exc)

    def _flush_delayed(self) -> None:
        t = self.t_s
        while self._delayed and self._delayed[0][0] <= t + 1e-12:
            self._send_raw(heapq.heappop(self._delayed)[2])

    def _statustext(self, severity: int, text: str) -> None:
        self.statustexts.append((self.t_s, severity, text))
        log.info("sitl-sim t=%.3f: %s", self.t_s, text)
        if self.config.statustext_gcs_only and not self._gcs_seen:
            return
        raw = text.encode("utf-8", "replace")
        if len(raw) <= 50:
            self._mav.send(self._mav.statustext_encode(severity, raw, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self._mav.send(self._mav.statustext_encode(severity, chunk, self._text_id, seq))

    def _emit_telemetry(self, lockstep: bool) -> None:
        t = self.t_s
        eps = 1e-9
        if lockstep:
            for mid in LOCKSTEP_ALWAYS:
                self._send_one(mid)
                iv = self.intervals_s.get(mid, 0.0)
                if iv > 0:
                    self._next_due[mid] = t + iv
            self._send_load_odometry()
            if self.load_interval_s > 0:
                self._next_load_due = t + self.load_interval_s
        for mid, iv in self.intervals_s.items():
            if iv <= 0 or (lockstep and mid == SYSTEM_TIME):
                continue
            due = self._next_due.get(mid, 0.0)
            if t + eps >= due:
                self._send_one(mid)
                nxt = due + iv
                self._next_due[mid] = nxt if nxt > t else t + iv
        if not lockstep and self.load_interval_s > 0 and t + eps >= self._next_load_due:
            self._send_load_odometry()
            nxt = self._next_load_due + self.load_interval_s
            self._next_load_due = nxt if nxt > t else t + self.load_interval_s
        if lockstep:
            # the end-of-burst marker is part of the lockstep protocol: latency faults do not
            # delay it (the state messages before it are), loss and blackout may drop it
            self._marker = True
            try:
                self._send_one(SYSTEM_TIME)
            finally:
                self._marker = False

    def _send_one(self, mid: int) -> bool:
        fn = self._enc.get(mid)
        if fn is None:
            return False
        fn()
        return True

    def _encoders(self) -> dict[int, Callable[[], None]]:
        tm = self.telemetry
        return {
            HEARTBEAT: self._send_heartbeat,
            SYS_STATUS: lambda: tm.sys_status(self.battery),
            SYSTEM_TIME: lambda: tm.system_time(self.t_s),
            ATTITUDE: lambda: tm.attitude(self.t_s, self._state),
            ATTITUDE_QUATERNION: lambda: tm.attitude_quaternion(self.t_s, self._state),
            LOCAL_POSITION_NED: lambda: tm.local_position(self.t_s, self._state),
            GLOBAL_POSITION_INT: lambda: tm.global_position(self.t_s, self._state, self.home_enu_m),
            GPS_RAW_INT: lambda: tm.gps_raw(self.t_s, self._state),
            HIGHRES_IMU: lambda: tm.highres_imu(self.t_s, self._state),
            BATTERY_STATUS: lambda: tm.battery(self.battery),
            EXTENDED_SYS_STATE: lambda: tm.extended_sys_state(self.landed_state),
            ODOMETRY: lambda: tm.odometry(self.t_s, self._state),
            NAMED_VALUE_FLOAT: lambda: tm.cable(self.t_s, self._state),
            HOME_POSITION: self._send_home,
            AUTOPILOT_VERSION: self._send_autopilot_version,
        }

    # -- telemetry: the encoders are in sitl_sim.wire.telemetry ---------------------------
    def _send_heartbeat(self) -> None:
        c = self.commander
        self.telemetry.heartbeat(c.armed, c.failsafe_t is not None, c.mode.custom_mode)

    def _repeat_heartbeat(self) -> None:
        seq = self._mav.seq
        self._mav.seq = (seq - 1) % 256
        self._send_heartbeat()
        self._mav.seq = seq

    def _send_home(self) -> None:
        self.telemetry.home(self.t_s, self.home_enu_m)

    def _send_autopilot_version(self) -> None:
        self.telemetry.autopilot_version()

    def _send_load_odometry(self) -> None:
        t = self.t_s
        lat = self.config.load_latency_s
        hist = self._load_hist
        if hist:
            t_meas, pos, vel = hist[0]
            for item in hist:
                if item[0] <= t - lat + 1e-9:
                    t_meas, pos, vel = item
                else:
                    break
        else:
            t_meas, pos, vel = t, self._state.load_pos_enu_m, self._state.load_vel_enu_m_s
        sigma = self.config.load_noise_m
        if sigma > 0:
            n = self._noise_rng.standard_normal(3)
            pos = (pos[0] + sigma * float(n[0]), pos[1] + sigma * float(n[1]), pos[2] + sigma * float(n[2]))
        self.telemetry.load_odometry(t_meas, pos, vel)
