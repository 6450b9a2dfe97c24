"""The per-mode guards: each mode's exit conditions on the measured state (with hysteresis and
a dwell), its timeout and its abort. Part of `companion.flight.modes.ModeMachine`."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from companion.flight.guards import HYSTERESIS, angle_deg, level_quat
from companion.flight.mode_entries import ModeEntries
from companion.flight.mode_state import HOLD, HOVER, LAND, LOWER, PULL, RAISE, RELEASE, SETDOWN, SETUP, TRACK
from companion.model.state import CargoParams, CargoState
from companion.model.vec3 import norm3, sub3

if TYPE_CHECKING:
    from companion.control.base import ControllerSet
    from companion.mission.schema import Mission


class ModeGuards(ModeEntries):
    """The per-mode guards (see the module docstring)."""

    def __init__(self, mission: Mission, controllers: ControllerSet, params: CargoParams) -> None:
        super().__init__(mission, controllers, params)
        lim = mission.limits
        self._slack_tol = mission.failsafes.cable_slack_tol_m
        self._track_err_max = lim.track_error_max_m
        # each mode's guard (Done has none)
        self._guards: dict[str, Callable[[CargoState, float], None]] = {
            SETUP: self._guard_setup,
            PULL: self._guard_pull,
            RAISE: self._guard_raise,
            TRACK: self._guard_track,
            HOLD: self._guard_hold,
            LOWER: self._guard_lower,
            SETDOWN: self._guard_set_down,
            RELEASE: self._guard_release,
            LAND: self._guard_land,
            HOVER: self._guard_hover,
        }

    def _slack_lost(self, s: CargoState, t: float) -> bool:
        """Tension lost: the cable shorter than l − tol (slack) — or longer than l + tol, which an
        intact cable cannot be (it broke, or the load state is wrong) — for the dwell → hover."""
        ux, uy, uz = s.uav_pos_enu_m
        lx, ly, lz = s.load_pos_enu_m
        dx, dy, dz = ux - lx, uy - ly, uz - lz
        d = math.sqrt(dx * dx + dy * dy + dz * dz)  # norm3(sub3(pu, pl)), unrolled: every step
        tol = self._slack_tol
        off = abs(d - self._l)
        guard = self._slack
        if guard.since is None and not off > tol:
            return False  # the dwell neither runs nor starts: update would change nothing
        if guard.update(t, off > tol, off > tol / HYSTERESIS):
            fs = self.mission.failsafes
            if d < self._l:
                what = f"|Tv−Tl| = {d:.3f} m < l − {tol:g} m"
            else:
                what = f"|Tv−Tl| = {d:.3f} m > l + {tol:g} m: cable broken or load state wrong"
            self._to_hover(
                s, f"abort: tension lost in {self._mode} ({what} for {fs.cable_slack_dwell_s:g} s)"
            )
            return True
        return False

    def _timeout(self, s: CargoState, t: float, timeout_s: float) -> bool:
        return self._past_move(t) > timeout_s

    def _cable_tol(self) -> float:
        """How far short of l the measured |T_v − T_l| may be and the cable still count as
        straight: the larger of setup.cable_tol_m and setup.cable_tol_rel·l (the plant's cable
        length is itself known only to a few per cent)."""
        sp = self.mission.phases.setup
        return max(sp.cable_tol_m, sp.cable_tol_rel * self._l)

    def _guard_setup(self, s: CargoState, t: float) -> None:
        sp = self.mission.phases.setup
        past = self._past_move(t)
        if past < 0.0 and not past > sp.timeout_s:
            # still moving: nothing below can fire (entering and staying need the move done, the
            # timeout counts from its end), so only the dwell timer is cleared, as it would be
            self._guard.update(t, False, False)
            return
        l = self._l
        e = sub3(s.uav_pos_enu_m, self._setup_target)
        err = norm3(e)
        speed = norm3(s.uav_vel_enu_m_s)
        dv = sub3(s.uav_pos_enu_m, s.load_pos_enu_m)
        d = norm3(dv)
        swing = math.degrees(math.acos(max(-1.0, min(1.0, dv[2] / d)))) if d > 1e-9 else 0.0
        att = angle_deg(s.uav_quat_wxyz, level_quat(self._yaw))
        rate = norm3(s.uav_omega_flu_rad_s)
        moved = past >= 0.0
        if moved and self._retargets < sp.retargets:
            lp, lp0 = s.load_pos_enu_m, self._setup_load
            shift = (lp[0] - lp0[0], lp[1] - lp0[1], 0.0)
            if math.hypot(shift[0], shift[1]) > max(
                sp.pos_tol_m, 0.5 * l * math.tan(math.radians(min(sp.swing_tol_deg, 80.0)))
            ):
                self._retarget_setup(s, shift)
                return
        # tolerances widen with the fluctuation measured after the move (disturbance, noise)
        sig_p = self._fl_pos.update(t, e) if moved else 0.0
        sig_v = self._fl_vel.update(t, s.uav_vel_enu_m_s) if moved else 0.0
        pos_max = sp.pos_tol_max_m if sp.pos_tol_max_m is not None else 0.5 * l
        vel_max = sp.vel_tol_max_m_s if sp.vel_tol_max_m_s is not None else 4.0 * sp.vel_tol_m_s
        pos_tol = min(sp.pos_tol_m + sp.noise_k * sig_p, pos_max)
        vel_tol = min(sp.vel_tol_m_s + sp.noise_k * sig_v, vel_max)
        cab_tol = self._cable_tol()
        enter = (
            moved
            and err <= pos_tol
            and speed <= vel_tol
            and d >= l - cab_tol
            and swing <= sp.swing_tol_deg
            and att <= sp.att_tol_deg
            and rate <= sp.rate_tol_rad_s
        )
        stay = (
            moved
            and err <= HYSTERESIS * pos_tol
            and speed <= HYSTERESIS * vel_tol
            and d >= l - HYSTERESIS * cab_tol
            and swing <= HYSTERESIS * sp.swing_tol_deg
            and att <= HYSTERESIS * sp.att_tol_deg
            and rate <= HYSTERESIS * sp.rate_tol_rad_s
        )
        if self._guard.update(t, enter, stay):
            self._to_pull(
                s,
                f"cable straight (|Tv−Tl| = {d:.3f} m ≥ l − {cab_tol:.3f} m, l = {l:g} m, swing "
                f"{swing:.1f}°) and UAV converged (error {err:.3f} m ≤ {pos_tol:.3f} m, speed "
                f"{speed:.3f} ≤ {vel_tol:.3f} m/s, attitude {att:.1f}°, rates {rate:.2f} rad/s) "
                f"for {sp.dwell_s:g} s"
                + (f"; target moved {self._retargets}× over the dragged load" if self._retargets else ""),
            )
        elif self._timeout(s, t, sp.timeout_s):
            self._to_land(
                s,
                f"abort: Setup timed out ({sp.timeout_s:g} s after the move; error {err:.3f} m "
                f"(tolerance {pos_tol:.3f} m), |Tv−Tl| = {d:.3f} m, swing {swing:.1f}°, "
                f"speed {speed:.3f} m/s)",
                abort=True,
            )

    def _guard_pull(self, s: CargoState, t: float) -> None:
        ph = self.mission.phases
        pp = ph.pull
        p = self.params
        d = norm3(sub3(s.uav_pos_enu_m, s.load_pos_enu_m))
        need = pp.thrust_ratio * p.m_v_kg * p.g_m_s2
        f = self._last_thrust_n
        lifted = s.load_pos_enu_m[2] - self._load_ground_z
        cab_tol = max(pp.cable_tol_m, ph.setup.cable_tol_rel * self._l)
        vz = s.uav_vel_enu_m_s[2]
        sink = 2.0 * ph.setup.vel_tol_m_s  # the UAV sinking faster than this: not pulling
        enter = d >= self._l - cab_tol and f >= need and vz >= -sink
        stay = d >= self._l - HYSTERESIS * cab_tol and f >= need * 0.95 and vz >= -HYSTERESIS * sink
        # slack again: short by more than the tolerance × hysteresis for failsafes.cable_slack_dwell_s
        slack = self._slack.update(t, d < self._l - HYSTERESIS * cab_tol, d < self._l - cab_tol)
        sinking = self._sink.update(t, vz < -sink, vz < -sink / HYSTERESIS)
        if self._guard.update(t, enter, stay):
            self._to_raise(
                s,
                f"cable straight (|Tv−Tl| = {d:.3f} m ≥ l − {cab_tol:.3f} m) and thrust {f:.2f} N ≥ "
                f"{need:.2f} N for {pp.dwell_s:g} s",
            )
        elif lifted > pp.liftoff_m:
            self._to_raise(
                s,
                f"load already {lifted:.3f} m off the ground (physics ahead of the guard; thrust {f:.2f} N)",
            )
        elif slack or sinking:
            what = (
                f"UAV sinking at {-vz:.2f} m/s" if sinking else f"cable slack (|Tv−Tl| = {d:.3f} m)"
            )
            if self._pull_retries < pp.retries:
                self._to_setup_again(
                    s,
                    f"{what} in Pull: back to Setup over the load "
                    f"(retry {self._pull_retries + 1} of {pp.retries})",
                )
            else:
                self._to_set_down(
                    s, f"abort: {what} in Pull after {pp.retries} retries", abort=True
                )
        elif self._timeout(s, t, pp.timeout_s):
            self._to_set_down(
                s,
                f"abort: Pull timed out after {pp.timeout_s:g} s (|Tv−Tl| = {d:.3f} m, thrust "
                f"{f:.2f} N < {need:.2f} N?)",
                abort=True,
            )

    def _guard_raise(self, s: CargoState, t: float) -> None:
        rp = self.mission.phases.raise_
        z = s.load_pos_enu_m[2]
        if z > self._load_max_z:  # max(self._load_max_z, z), without the call
            self._load_max_z = z
        lifted = self._load_max_z - self._load_ground_z
        if lifted < rp.liftoff_m and (self._local(t) >= rp.liftoff_timeout_s or self._past_move(t) >= 0.0):
            max_n = getattr(getattr(self.mission, "vehicle", None), "max_total_thrust_n", None)
            of_max = f" of max {max_n:.2f} N" if isinstance(max_n, float) else ""
            self._to_set_down(
                s,
                f"abort: the load did not leave the ground within {rp.liftoff_timeout_s:g} s "
                f"of Raise (rose {lifted:.3f} m, thrust {self._last_thrust_n:.2f} N{of_max}): set down",
                abort=True,
            )
            return
        if lifted >= rp.liftoff_m and self._slack_lost(s, t):
            return
        if self._past_move(t) >= 0.0:
            self._end_of_reference(s, t, rp.settle_tol_m, rp.timeout_s, self._to_track, "raised")

    def _end_of_reference(
        self,
        s: CargoState,
        t: float,
        settle_tol: float | None,
        timeout_s: float,
        nxt: Callable[[CargoState, str], None],
        what: str,
    ) -> None:
        """The move has ended (callers check `_past_move(t) >= 0`): settle, go on, or time out."""
        if settle_tol is None:
            nxt(s, f"{what}: reference finished")
            return
        err = norm3(sub3(s.load_pos_enu_m, self._ref_end().pos_enu_m))
        if self._guard.update(t, err <= settle_tol, err <= HYSTERESIS * settle_tol):
            nxt(s, f"{what}: load within {settle_tol:g} m of the reference (error {err:.3f} m)")
        elif self._timeout(s, t, timeout_s):
            self._to_hover(
                s, f"abort: {self._mode} did not settle within {timeout_s:g} s (error {err:.3f} m)"
            )

    def _track_error_exceeded(self, s: CargoState, t: float) -> bool:
        """The load farther than limits.track_error_max_m from its reference for the dwell: the
        mission is not flying within its limits → the abort path (and not `completed`)."""
        lx, ly, lz = s.load_pos_enu_m
        rx, ry, rz = self._ref_now(t).pos_enu_m
        dx, dy, dz = lx - rx, ly - ry, lz - rz
        err = math.sqrt(dx * dx + dy * dy + dz * dz)  # norm3(sub3(pl, pr)), unrolled: every step
        err_max = self._track_err_max
        guard = self._track_err
        if guard.since is None and not err > err_max:
            return False  # the dwell neither runs nor starts: update would change nothing
        if guard.update(t, err > err_max, err > err_max / HYSTERESIS):
            lim = self.mission.limits
            self._to_hover(
                s, f"abort: {self._mode} error {err:.3f} m > limit {lim.track_error_max_m:g} m "
                f"(limits.track_error_max_m) for {lim.track_error_dwell_s:g} s"
            )
            return True
        return False

    def _guard_track(self, s: CargoState, t: float) -> None:
        if self._slack_lost(s, t) or self._track_error_exceeded(s, t):
            return
        if self._past_move(t) >= 0.0:
            tp = self.mission.phases.track
            self._end_of_reference(s, t, tp.settle_tol_m, tp.timeout_s, self._to_hold, "trajectory done")

    def _guard_hold(self, s: CargoState, t: float) -> None:
        if self._slack_lost(s, t) or self._track_error_exceeded(s, t):
            return
        if self._past_move(t) >= 0.0:
            if self.mission.phases.delivery:
                self._to_lower(s, "hold done: lowering")
            else:
                self._to_done(s, "hold done: mission complete (load held in hover)")

    def _guard_lower(self, s: CargoState, t: float) -> None:
        lp = self.mission.phases.lower
        assert lp is not None  # Lower is entered only on a delivery mission
        if self._slack_lost(s, t):
            return
        if self._past_move(t) >= 0.0:
            self._end_of_reference(s, t, lp.settle_tol_m, lp.timeout_s, self._to_set_down, "lowered")

    def _guard_set_down(self, s: CargoState, t: float) -> None:
        sp = self.mission.phases.set_down
        d = norm3(sub3(s.uav_pos_enu_m, s.load_pos_enu_m))
        vload = norm3(s.load_vel_enu_m_s)
        h = s.load_pos_enu_m[2] - self._load_ground_z
        enter = d < self._l - sp.cable_tol_m and vload <= sp.vel_tol_m_s and h <= sp.ground_tol_m
        stay = (
            d < self._l - sp.cable_tol_m / HYSTERESIS
            and vload <= HYSTERESIS * sp.vel_tol_m_s
            and h <= HYSTERESIS * sp.ground_tol_m
        )
        if self._guard.update(t, enter, stay):
            self._to_release(
                s,
                f"load on the ground, cable slack (|Tv−Tl| = {d:.3f} m, load speed "
                f"{vload:.3f} m/s) for {sp.dwell_s:g} s",
            )
        elif self._timeout(s, t, sp.timeout_s):
            self._to_land(
                s,
                f"abort: SetDown saw no slack cable within {sp.timeout_s:g} s (|Tv−Tl| = {d:.3f} m)",
                abort=True,
            )

    def _guard_release(self, s: CargoState, t: float) -> None:
        if self._past_move(t) >= 0.0:
            self._to_land(s, "released: landing beside the load")

    def _guard_land(self, s: CargoState, t: float) -> None:
        lp = self.mission.phases.land
        h = s.uav_pos_enu_m[2] - self._uav_ground_z
        speed = norm3(s.uav_vel_enu_m_s)
        enter = h <= lp.touchdown_tol_m and speed <= lp.vel_tol_m_s
        stay = h <= HYSTERESIS * lp.touchdown_tol_m and speed <= HYSTERESIS * lp.vel_tol_m_s
        if self._guard.update(t, enter, stay):
            self._to_done(s, f"landed (height {h:.3f} m, speed {speed:.3f} m/s for {lp.dwell_s:g} s)")
        elif self._timeout(s, t, lp.timeout_s):
            self._to_done(
                s, f"abort: touchdown not confirmed within {lp.timeout_s:g} s (height {h:.3f} m)", abort=True
            )

    def _guard_hover(self, s: CargoState, t: float) -> None:
        if self._past_move(t) < 0.0:
            return
        lifted = s.load_pos_enu_m[2] - self._load_ground_z
        if lifted > self.mission.phases.pull.liftoff_m:
            # the load still hangs: set it down first, so the landing point is beside where it lies
            self._to_set_down(
                s, f"hovered after abort: setting the load down (it is {lifted:.2f} m up)", abort=True
            )
        else:
            self._to_land(s, "hovered after abort: landing")
