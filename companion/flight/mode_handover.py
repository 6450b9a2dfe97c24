"""The hand-overs between the load law and the pose law while the load hangs: the load's weight
fed forward when the pose controller takes over (SetDown, Hover), and the slack recovery when
the load law asks the cable to push. Part of `companion.flight.modes.ModeMachine`."""

from __future__ import annotations

from companion.flight.guards import level_quat, up_by
from companion.flight.limits import tilt_deg
from companion.flight.mode_state import HOVER, SETDOWN, ModeState
from companion.model.state import CargoState, Command, Reference
from companion.model.vec3 import norm3, sub3

# the hanging load's weight fed forward to the pose law (SetDown, Hover) ramps out over this once
# the load is within TOUCH_M of its ground height
TOUCH_M = 0.01
WEIGHT_RAMP_S = 0.5


class ModeHandover(ModeState):
    """The load-law/pose-law hand-overs (see the module docstring)."""

    def _with_load_weight(self, state: CargoState, ref: Reference) -> Reference:
        """The pose controller flies the UAV alone; when it takes over a hanging load (SetDown
        after Lower, Hover after an abort), the load's weight is fed forward along the measured
        cable, so the hand-over from the load law has no thrust step ((m_v + m_l) g → m_v g
        dropped the load at 2-3× the set-down speed). It fades out as the cable slackens, and
        from the moment the load is within TOUCH_M of its ground height it ramps to zero over
        WEIGHT_RAMP_S: a load resting on the ground weighs nothing on the cable, and a weight
        still fed forward would hold the cable taut (no slack, SetDown times out)."""
        if ref.target != "uav" or self._mode not in (SETDOWN, HOVER):
            return ref
        p = self.params
        t = state.t_s
        if self._weight_off_t is None and state.load_pos_enu_m[2] - self._load_ground_z <= TOUCH_M:
            self._weight_off_t = t
        w_t = 1.0 if self._weight_off_t is None else 1.0 - (t - self._weight_off_t) / WEIGHT_RAMP_S
        dv = sub3(state.uav_pos_enu_m, state.load_pos_enu_m)
        d = norm3(dv)
        fade = self.mission.phases.set_down.cable_tol_m
        w_d = min((d - (self._l - fade)) / fade, 1.0)
        if d < 1e-9 or w_d <= 0.0 or w_t <= 0.0:
            return ref
        a = w_d * w_t * p.m_l_kg * p.g_m_s2 / (p.m_v_kg * d)  # m_l g along the cable unit vector, per m_v
        acc = ref.acc_enu_m_s2
        return Reference(ref.t_s, ref.pos_enu_m, ref.vel_enu_m_s,
                         (acc[0] + a * dv[0], acc[1] + a * dv[1], acc[2] + a * dv[2]),
                         ref.jerk_enu_m_s3, ref.snap_enu_m_s4, ref.yaw_rad, ref.yaw_rate_rad_s, "uav")

    def _slack_recovery(self, state: CargoState, ref: Reference, *, first: bool) -> Command:
        """The load law asks for a cable tension ≤ 0 or a downward cable (the load thrown up,
        above its reference): that cannot be commanded through a cable. The UAV alone (pose
        controller) follows the load reference one cable length up until the law asks for a
        positive tension again; a cable that stays slack trips the tension-lost guard."""
        self._slack_recoveries += 1
        if first:  # the pose law last ran modes ago: a fresh integration clock, not one long step
            self.controllers.pose.reset()
        uav_ref = Reference(ref.t_s, up_by(ref.pos_enu_m, self._l), ref.vel_enu_m_s, ref.acc_enu_m_s2,
                            ref.jerk_enu_m_s3, ref.snap_enu_m_s4, ref.yaw_rad, ref.yaw_rate_rad_s, "uav")
        cmd = self.controllers.pose.update(state, uav_ref)
        if tilt_deg(cmd.quat_wxyz) > self.mission.limits.tilt_max_deg:
            # the UAV itself is above and rising faster than gravity can stop it: fall with the
            # load (level, no thrust) rather than flip over to push down
            cmd = Command(quat_wxyz=level_quat(self._yaw), thrust_n=0.0, debug=cmd.debug)
        cmd.debug["slack_recovery"] = 1.0
        return cmd


def tension_not_positive(state: CargoState, cmd: Command) -> bool:
    """The load law's command asks the cable to push: its desired cable direction q_c^d = A/|A|
    points down, or the tension it commands, m_l (q_c·A) = m_l |A| (q_c·q_c^d), is ≤ 0 (q_c the
    measured cable direction, load → UAV)."""
    dbg = cmd.debug
    qz = dbg.get("qcd_z")
    if qz is None:
        return False
    if qz <= 0.0:
        return True
    pu, pl = state.uav_pos_enu_m, state.load_pos_enu_m
    # (pu − pl) · q_c^d, unrolled: every control step of the load law
    return (pu[0] - pl[0]) * dbg["qcd_x"] + (pu[1] - pl[1]) * dbg["qcd_y"] + (pu[2] - pl[2]) * qz <= 0.0
