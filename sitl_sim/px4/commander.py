"""PX4-like commander logic for the simulator shell: modes, arming, offboard rules, failsafe,
parameters and a small position controller (Hold / Position / Land / Takeoff / offboard position
setpoints). Pure: no asyncio, no sockets, no MAVLink encoding; the server turns its decisions
into messages. Internal frames ENU/FLU.

What it reproduces (docs/sitl.md, notes/MAVLINK.md):
- PX4 main/sub modes and custom_mode encoding (main << 16 | sub << 24).
- Disarmed: any supported mode may be chosen. Arming in OFFBOARD, and switching to OFFBOARD
  while armed, need a setpoint stream (> 2 Hz) of at least SIM_OF_STRM_T (1 s) — otherwise
  TEMPORARILY_REJECTED (the switch while armed is answered ACCEPTED then TEMPORARILY_REJECTED,
  as a real PX4 did) and the mode stays.
- Offboard loss: no setpoint for COM_OF_LOSS_T → "Failsafe activated" and at once the
  COM_OBL_RC_ACT action, default 0 = Position, as the real PX4 SITL does (docs/px4_fidelity.md:
  it reports POSCTL 1.0–1.2 s after the last setpoint and, with no manual control, descends at
  ~0.75 m/s and lands). Without sticks (this simulator has no RC) Position/Altitude/Manual
  descend at MPC_LAND_SPEED while showing the mode (`descending`); 3/4 Land, 5 Hold,
  6/7 disarm. A stream that returns gives OFFBOARD back (PX4 did within 0.5 s of the first
  setpoint).
- Auto-disarm after landing as PX4's land detector and COM_DISARM_LAND do it, in any mode (Land,
  the failsafe descent, OFFBOARD): PX4 on our physics disarmed 8.34 s (failsafe descent) and
  8.59 s (Land) after the UAV's touchdown (`python -m sitl_sim.hil.rate_trace --land-mode`); its
  rotor commands fell to idle, the land detector's "landed", 6.3-6.6 s after touchdown (its
  position controller first winds the thrust down to MPC_THR_MIN), then COM_DISARM_LAND (2 s).
  The stand-in does not model that thrust wind-down: it declares "landed" SIM_LAND_DET_T (6.4 s,
  the measured middle) after touchdown and disarms COM_DISARM_LAND later. COM_DISARM_PRFLT if
  armed and never took off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from sitl_sim.plant.types import Vec3

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4


class Mode(Enum):
    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def label(self) -> str:
        return {
            "HOLD": "Hold",
            "POSCTL": "Position",
            "ALTCTL": "Altitude",
            "MANUAL": "Manual",
            "TAKEOFF": "Takeoff",
            "MISSION": "Mission",
            "RTL": "Return",
            "LAND": "Land",
            "OFFBOARD": "Offboard",
        }[self.name]


def mode_from_px4(main: int, sub: int) -> Mode | None:
    if main == 4 and sub == 0:
        sub = 3  # AUTO without a sub mode: PX4 treats it as Loiter
    if main != 4:
        sub = 0
    for m in Mode:
        if m.value == (main, sub):
            return m
    return None


def mode_from_custom(custom_mode: int) -> Mode | None:
    return mode_from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


# ---------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ParamSpec:
    default: float
    lo: float
    hi: float
    is_int: bool = False
    read_only: bool = False


def commander_param_specs(hover_thrust_norm: float) -> dict[str, ParamSpec]:
    return {
        "COM_OF_LOSS_T": ParamSpec(1.0, 0.0, 60.0),
        "COM_OBL_RC_ACT": ParamSpec(0, 0, 7, is_int=True),  # PX4's default (Position)
        "COM_FAIL_ACT_T": ParamSpec(5.0, 0.0, 25.0),
        "COM_DISARM_LAND": ParamSpec(2.0, -1.0, 20.0),
        "COM_DISARM_PRFLT": ParamSpec(10.0, -1.0, 20.0),
        "SIM_OF_STRM_T": ParamSpec(1.0, 0.0, 10.0),
        # touchdown -> PX4's land detector "landed", measured on our physics (module docstring)
        "SIM_LAND_DET_T": ParamSpec(6.4, 0.0, 20.0),
        "MPC_THR_HOVER": ParamSpec(hover_thrust_norm, 0.1, 0.8),
        "MPC_XY_P": ParamSpec(0.95, 0.0, 2.0),
        "MPC_Z_P": ParamSpec(1.0, 0.1, 1.5),
        "MPC_XY_VEL_P_ACC": ParamSpec(1.8, 1.2, 5.0),
        "MPC_XY_VEL_I_ACC": ParamSpec(0.4, 0.0, 60.0),
        "MPC_Z_VEL_P_ACC": ParamSpec(4.0, 2.0, 15.0),
        "MPC_Z_VEL_I_ACC": ParamSpec(2.0, 0.2, 3.0),
        "MPC_XY_VEL_MAX": ParamSpec(12.0, 0.0, 20.0),
        "MPC_Z_VEL_MAX_UP": ParamSpec(3.0, 0.5, 8.0),
        "MPC_Z_VEL_MAX_DN": ParamSpec(1.5, 0.5, 4.0),
        "MPC_TILTMAX_AIR": ParamSpec(45.0, 20.0, 89.0),
        "MPC_LAND_SPEED": ParamSpec(0.7, 0.6, 3.0),
        "MIS_TAKEOFF_ALT": ParamSpec(2.5, 0.0, 100.0),
    }


# ---------------------------------------------------------------------------------------
# position controller (PX4-like cascade: P on position → PI on velocity → thrust vector)
# ---------------------------------------------------------------------------------------
def _quat_from_z_yaw(z: Vec3, yaw_rad: float) -> tuple[float, float, float, float]:
    """Attitude (FLU→ENU) whose body z is `z` (unit) and whose heading is `yaw_rad` (ENU)."""
    c1 = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    b2 = (z[1] * c1[2] - z[2] * c1[1], z[2] * c1[0] - z[0] * c1[2], z[0] * c1[1] - z[1] * c1[0])
    n = math.sqrt(b2[0] ** 2 + b2[1] ** 2 + b2[2] ** 2)
    if n < 1e-9:
        b2 = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    else:
        b2 = (b2[0] / n, b2[1] / n, b2[2] / n)
    b1 = (b2[1] * z[2] - b2[2] * z[1], b2[2] * z[0] - b2[0] * z[2], b2[0] * z[1] - b2[1] * z[0])
    m00, m10, m20 = b1
    m01, m11, m21 = b2
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def yaw_of(q: tuple[float, float, float, float]) -> float:
    """ENU heading (rad) of an attitude FLU→ENU: the direction of body x projected on the ground."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass
class PositionController:
    """Position/velocity setpoints (ENU) → attitude (FLU→ENU) + normalised thrust."""

    g_m_s2: float
    params: dict[str, float]
    _int: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def reset(self) -> None:
        self._int = [0.0, 0.0, 0.0]

    def preset_vertical(self, acc_m_s2: float) -> None:
        """Start the vertical integrator at `acc_m_s2` (clamped like the integrator): bumpless
        entry into an autopilot mode at the thrust being flown."""
        self._int[2] = max(-5.0, min(5.0, acc_m_s2))

    def update(
        self,
        pos_enu_m: Vec3,
        vel_enu_m_s: Vec3,
        pos_sp: Vec3 | None,
        vel_sp: Vec3,
        acc_ff: Vec3,
        yaw_sp_rad: float,
        dt_s: float,
    ) -> tuple[tuple[float, float, float, float], float]:
        p = self.params
        kxy, kz = p["MPC_XY_P"], p["MPC_Z_P"]
        v_cmd = list(vel_sp)
        if pos_sp is not None:
            v_cmd[0] += kxy * (pos_sp[0] - pos_enu_m[0])
            v_cmd[1] += kxy * (pos_sp[1] - pos_enu_m[1])
            v_cmd[2] += kz * (pos_sp[2] - pos_enu_m[2])
        vxy = math.hypot(v_cmd[0], v_cmd[1])
        vmax = p["MPC_XY_VEL_MAX"]
        if vxy > vmax:
            v_cmd[0] *= vmax / vxy
            v_cmd[1] *= vmax / vxy
        v_cmd[2] = min(p["MPC_Z_VEL_MAX_UP"], max(-p["MPC_Z_VEL_MAX_DN"], v_cmd[2]))
        kp = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        ki = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            e = v_cmd[i] - vel_enu_m_s[i]
            self._int[i] = min(5.0, max(-5.0, self._int[i] + ki[i] * e * dt_s))
            acc[i] = acc_ff[i] + kp[i] * e + self._int[i]
        g = self.g_m_s2
        f = [acc[0], acc[1], max(acc[2] + g, 0.1 * g)]
        tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        fxy = math.hypot(f[0], f[1])
        lim = f[2] * math.tan(tilt_max)
        if fxy > lim:
            f[0] *= lim / fxy
            f[1] *= lim / fxy
        n = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
        z = (f[0] / n, f[1] / n, f[2] / n)
        thrust = min(1.0, max(0.0, n / g * p["MPC_THR_HOVER"]))
        return _quat_from_z_yaw(z, yaw_sp_rad), thrust


# ---------------------------------------------------------------------------------------
# commander
# ---------------------------------------------------------------------------------------
@dataclass
class Decision:
    """What the server must send after a commander call."""

    acks: list[int] = field(default_factory=list)  # MAV_RESULT values, in order
    texts: list[tuple[int, str]] = field(default_factory=list)  # (severity, text)
    heartbeat: bool = False


class Commander:
    """Arming state, flight mode, offboard stream tracking and the offboard-loss failsafe."""

    def __init__(self, params: dict[str, float]) -> None:
        self.params = params
        self.armed = False
        self.mode = Mode.HOLD
        self.last_sp_t: float | None = None
        self.stream_start_t: float | None = None
        self.armed_t = 0.0
        self.took_off = False
        self.landed_since: float | None = None
        self.failsafe_t: float | None = None  # when the offboard-loss failsafe fired
        # the failsafe put the vehicle in a manual mode without manual control: it descends
        self.failsafe_descend = False
        self.mode_changed_t = 0.0
        self.events: list[tuple[float, str]] = []  # (t, what) for tests and logs

    @property
    def descending(self) -> bool:
        """True while the vehicle must descend at MPC_LAND_SPEED though the mode is not Land (the
        offboard-loss failsafe's manual mode, with no manual control)."""
        return self.armed and self.failsafe_descend and self.mode is Mode.POSCTL

    # -- offboard stream ------------------------------------------------------------------
    def on_setpoint(self, t: float) -> None:
        if self.last_sp_t is None or t - self.last_sp_t > 0.5:
            self.stream_start_t = t
        self.last_sp_t = t

    def stream_ok(self, t: float) -> bool:
        if self.last_sp_t is None or self.stream_start_t is None:
            return False
        return t - self.last_sp_t <= 0.5 and t - self.stream_start_t >= self.params["SIM_OF_STRM_T"] - 1e-9

    def stream_alive(self, t: float) -> bool:
        # lost once COM_OF_LOSS_T has elapsed since the last setpoint (1e-9 s for float sums)
        return self.last_sp_t is not None and t - self.last_sp_t < self.params["COM_OF_LOSS_T"] - 1e-9

    # -- commands -------------------------------------------------------------------------
    def _set_mode(self, t: float, mode: Mode, d: Decision, why: str = "") -> None:
        if mode is not self.mode:
            self.mode = mode
            self.mode_changed_t = t
            d.heartbeat = True
            self.events.append((t, f"mode {mode.name}{' (' + why + ')' if why else ''}"))

    def request_arm(self, t: float, arm: bool, force: bool, landed: bool, battery_ok: bool) -> Decision:
        d = Decision()
        if arm:
            if self.armed:
                d.acks.append(ACCEPTED)
                return d
            reason = ""
            if not force:
                if self.mode is Mode.OFFBOARD and not self.stream_ok(t):
                    reason = "Arming denied: Resolve system health failures first"
                elif self.mode in (Mode.MANUAL, Mode.ALTCTL, Mode.MISSION, Mode.RTL, Mode.LAND):
                    reason = f"Arming denied: not possible in {self.mode.label} mode"
                elif not battery_ok:
                    reason = "Arming denied: low battery"
                elif not landed:
                    reason = "Arming denied: vehicle not landed"
            if reason:
                d.acks.append(TEMPORARILY_REJECTED)
                d.texts.append((SEV_CRITICAL, reason))
                return d
            self.armed = True
            self.armed_t = t
            self.took_off = False
            self.landed_since = None
            self.failsafe_t = None
            self.failsafe_descend = False
            self.events.append((t, "armed"))
            d.acks.append(ACCEPTED)
            d.texts.append((SEV_INFO, "Armed by external command"))
            d.heartbeat = True
            return d
        if not self.armed:
            d.acks.append(ACCEPTED)
            return d
        if not landed and not force:
            d.acks.append(DENIED)
            d.texts.append((SEV_CRITICAL, "Disarming denied: not landed"))
            return d
        self._disarm(t, d, "Disarmed by external command")
        d.acks.append(ACCEPTED)
        return d

    def _disarm(self, t: float, d: Decision, text: str) -> None:
        self.armed = False
        self.failsafe_t = None
        self.failsafe_descend = False
        self.events.append((t, "disarmed"))
        d.texts.append((SEV_INFO, text))
        d.heartbeat = True

    def request_mode(self, t: float, mode: Mode | None) -> Decision:
        d = Decision()
        if mode is None:
            d.acks.append(UNSUPPORTED)
            d.texts.append((SEV_WARNING, "Unsupported flight mode"))
            return d
        if mode in (Mode.MANUAL, Mode.ALTCTL, Mode.MISSION, Mode.RTL):
            d.acks.append(TEMPORARILY_REJECTED)
            d.texts.append((SEV_CRITICAL, f"Switching to {mode.label} is currently not possible"))
            return d
        if mode is Mode.OFFBOARD and self.armed and not self.stream_ok(t):
            # what a real PX4 SITL did: ACCEPTED, then TEMPORARILY_REJECTED, and the mode stays
            d.acks += [ACCEPTED, TEMPORARILY_REJECTED]
            d.texts.append((SEV_CRITICAL, "Switching to Offboard is currently not possible"))
            return d
        self.failsafe_t = None
        self.failsafe_descend = False
        self._set_mode(t, mode, d, "command")
        d.acks.append(ACCEPTED)
        return d

    # -- periodic -------------------------------------------------------------------------
    def update(self, t: float, landed: bool, in_air: bool, battery_ok: bool) -> Decision:
        d = Decision()
        p = self.params
        if not self.armed:
            return d
        if in_air:
            self.took_off = True
        # offboard-loss failsafe: the COM_OBL_RC_ACT action at once
        if self.mode is Mode.OFFBOARD and self.failsafe_t is None and not self.stream_alive(t):
            self.failsafe_t = t
            d.texts.append((SEV_CRITICAL, "Failsafe activated: offboard signal lost"))
            action = int(p["COM_OBL_RC_ACT"])
            if action in (6, 7):
                d.texts.append((SEV_CRITICAL, "Failsafe: motors stopped"))
                self._disarm(t, d, "Disarmed by failsafe")
                return d
            if action in (3, 4):
                d.texts.append((SEV_CRITICAL, "Failsafe: landing"))
                self._set_mode(t, Mode.LAND, d, "offboard loss")
            elif action == 5:
                d.texts.append((SEV_INFO, "Failsafe: holding"))
                self._set_mode(t, Mode.HOLD, d, "offboard loss")
            else:
                # a manual mode with no manual control: PX4 shows it and descends
                d.texts.append((SEV_CRITICAL, "Failsafe: no manual control, descending"))
                self._set_mode(t, Mode.POSCTL, d, "offboard loss")
                self.failsafe_descend = True
        elif self.failsafe_t is not None and self.mode is not Mode.OFFBOARD and self.stream_alive(t):
            # PX4's failsafe clears when the offboard stream is back: to OFFBOARD again
            d.texts.append((SEV_INFO, "Failsafe: offboard signal regained"))
            self._set_mode(t, Mode.OFFBOARD, d, "offboard regained")
            self.failsafe_t = None
            self.failsafe_descend = False
        # auto-disarm
        if landed:
            if self.landed_since is None:
                self.landed_since = t
        else:
            self.landed_since = None
        dl = p["COM_DISARM_LAND"]
        if (
            self.took_off
            and landed
            and dl >= 0
            and self.landed_since is not None
            and t - self.landed_since >= p["SIM_LAND_DET_T"] + dl - 1e-9
        ):
            self._disarm(t, d, "Disarmed by landing")
        dp = p["COM_DISARM_PRFLT"]
        if self.armed and not self.took_off and dp > 0 and t - self.armed_t >= dp - 1e-9 and landed:
            self._disarm(t, d, "Disarmed by auto preflight disarming")
        return d
