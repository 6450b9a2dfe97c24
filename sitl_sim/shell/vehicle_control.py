"""What the vehicle flies each tick, as PX4 would: in OFFBOARD the client's last setpoint
(attitude, body rates or position through PX4's position controller), otherwise the autopilot's
own modes (Hold/Position at the position where the mode was entered, Land, Takeoff); disarmed or
idle on the ground, the rotors stopped. Mode entry (hold point, bumpless vertical integrator),
the takeoff target and MAVLink's landed state are here too."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from sitl_sim.plant.inner_loop import InnerLoopSim
from sitl_sim.plant.physics import Plant, PlantState
from sitl_sim.px4.commander import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    Commander,
    Mode,
    PositionController,
    yaw_of,
)
from sitl_sim.wire.setpoints import Setpoint

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(eq=False)
class VehicleControl:
    """The vehicle side of a tick over the plant, its inner loop and PX4's position controller;
    ``state()`` is the plant state the server last measured, ``params`` the live parameters."""

    plant: Plant
    inner: InnerLoopSim
    commander: Commander
    posctl: PositionController
    params: Mapping[str, float]
    g_m_s2: float
    state: Callable[[], PlantState]
    setpoint: Setpoint | None = None  # the last offboard setpoint taken
    last_thrust_norm: float = 0.0
    hold_pos: Vec3 | None = None  # where the current mode was entered
    hold_yaw: float = 0.0
    takeoff_z: float = 0.0
    _mode_seen: Mode = field(init=False)

    def __post_init__(self) -> None:
        self._mode_seen = self.commander.mode

    # -- setpoints ------------------------------------------------------------------------
    def held_thrust_norm(self) -> float:
        """The thrust an attitude setpoint without a thrust field keeps flying."""
        prev = self.setpoint
        return prev.thrust_norm if prev is not None and prev.kind != "pos" else self.last_thrust_norm

    def take_setpoint(self, sp: Setpoint) -> None:
        if sp.kind == "pos" and (self.setpoint is None or self.setpoint.kind != "pos"):
            self.posctl.reset()
        self.setpoint = sp

    # -- modes ----------------------------------------------------------------------------
    def check_mode_entry(self) -> None:
        """On a new mode: hold here, reset the position controller (bumpless vertically)."""
        mode = self.commander.mode
        if mode is self._mode_seen:
            return
        self._mode_seen = mode
        s = self.state()
        self.hold_pos = s.uav_pos_enu_m
        self.hold_yaw = yaw_of(s.uav_quat_wxyz)
        self.posctl.reset()
        hover = self.params["MPC_THR_HOVER"]
        if self.last_thrust_norm > 0:
            # bumpless: start the vertical integrator at the thrust being flown now
            g = self.g_m_s2
            self.posctl.preset_vertical(self.last_thrust_norm / hover * g - g)
        if mode is Mode.TAKEOFF:
            self.takeoff_z = s.uav_pos_enu_m[2] + self.params["MIS_TAKEOFF_ALT"]

    def takeoff_done(self, s: PlantState) -> bool:
        """In Takeoff, armed, within 0.1 m of the takeoff altitude."""
        return (
            self.commander.mode is Mode.TAKEOFF
            and self.commander.armed
            and self.hold_pos is not None
            and s.uav_pos_enu_m[2] >= self.takeoff_z - 0.1
        )

    def landed_state(self, s: PlantState) -> int:
        """EXTENDED_SYS_STATE's landed_state."""
        if s.uav_on_ground:
            return LANDED_ON_GROUND
        mode = self.commander.mode
        if not self.commander.armed and s.uav_pos_enu_m[2] < 0.05:
            return LANDED_ON_GROUND
        if mode is Mode.TAKEOFF:
            return LANDED_TAKEOFF
        if mode is Mode.LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    # -- one tick -------------------------------------------------------------------------
    def control(self, h: float) -> None:
        """Fly ``h`` seconds of the current mode (the plant steps inside)."""
        s = self.state()
        n = round(h / self.plant.dt_s)
        if not self.commander.armed:
            self.idle(n)
            return
        mode = self.commander.mode
        sp = self.setpoint
        if mode is Mode.OFFBOARD and sp is not None:
            if sp.kind == "pos":
                yaw = sp.yaw_enu if sp.yaw_enu is not None else yaw_of(s.uav_quat_wxyz)
                q, thr = self.posctl.update(
                    s.uav_pos_enu_m, s.uav_vel_enu_m_s, sp.pos_enu, sp.vel_enu, sp.acc_enu, yaw, h
                )
                self.fly_attitude(q, thr, h, (0.0, 0.0, sp.yaw_rate or 0.0))
            elif sp.kind == "rates" or not sp.use_att:
                self.last_thrust_norm = sp.thrust_norm
                self.inner.step_rates(sp.rates_flu, sp.thrust_norm, h)
            else:
                self.fly_attitude(sp.quat_enu_flu, sp.thrust_norm, h, sp.rates_flu)
            return
        # the autopilot's own modes: Hold / Position / Land / Takeoff (and OFFBOARD without any setpoint)
        hold = self.hold_pos or s.uav_pos_enu_m
        if mode is Mode.LAND:
            if s.uav_on_ground:
                self.idle(n)
                return
            q, thr = self.posctl.update(
                s.uav_pos_enu_m,
                s.uav_vel_enu_m_s,
                (hold[0], hold[1], s.uav_pos_enu_m[2]),
                (0.0, 0.0, -self.params["MPC_LAND_SPEED"]),
                ZERO3,
                self.hold_yaw,
                h,
            )
            self.fly_attitude(q, thr, h, ZERO3)
            return
        if mode is Mode.TAKEOFF:
            target = (hold[0], hold[1], self.takeoff_z)
        else:
            if s.uav_on_ground and not self.commander.took_off:
                self.idle(n)  # armed on the ground in Hold/Position: motors at idle, stays put
                return
            target = hold
        q, thr = self.posctl.update(
            s.uav_pos_enu_m, s.uav_vel_enu_m_s, target, ZERO3, ZERO3, self.hold_yaw, h
        )
        self.fly_attitude(q, thr, h, ZERO3)

    def idle(self, n: int) -> None:
        """Rotors stopped for ``n`` physics steps, the inner loop reset."""
        self.inner.reset()
        self.last_thrust_norm = 0.0
        self.plant.step_rotors((0.0, 0.0, 0.0, 0.0), n)

    def fly_attitude(self, q: Quat, thr: float, h: float, ff: Vec3) -> None:
        self.last_thrust_norm = thr
        self.inner.step_attitude(q, thr, h, ff)
