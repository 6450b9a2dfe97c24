"""The attitude lead (boundary.SetpointRateLead): right for any MC_*_P the autopilot reports.

The lead that carried the controllers' designed feed-forward cancelled the feedback on a stock
PX4 (MC_*_P = 4): 23.6° of pitch asked for, 0.9° sent, Setup never converged. These tests hold
the lead to what it promises through PX4's attitude P law (sitl_sim's model of it), for gains
across 4-12 and PX4's defaults, and fly paper_sim1 on the stand-in with MC_*_P = 4.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.algebra.quaternion import Quaternion
from companion.flight.modes import ModeStep
from companion.flight.step import MissionStep
from companion.link import boundary as b
from companion.model.state import Command, Reference
from sitl_sim.plant.inner_loop import InnerLoopGains, attitude_rate_setpoint

PX4_DEFAULTS = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P of a stock PX4
GAINS = [(k, k, 2.8) for k in (4.0, 5.0, 8.0, 10.0, 12.0)] + [PX4_DEFAULTS]


def _px4(gains):
    return dataclasses.replace(InnerLoopGains(), MC_ROLL_P=gains[0], MC_PITCH_P=gains[1], MC_YAW_P=gains[2])


def _angle(q1, q2) -> float:
    return math.hypot(*b.body_rotation_vector(q1, q2))


class _StillMachine:
    """A mode machine whose controller asks for one tilted attitude with a large designed
    feed-forward against it (what the dual-quaternion controller gives in Setup while the
    vehicle is not yet moving: Ḟ of the designed error dynamics opposes F)."""

    def __init__(self, quat, ff) -> None:
        self.transitions: list = []
        self.quat, self.ff, self.t = quat, ff, 0.0

    def step(self, state):
        ref = Reference(t_s=state.t_s, pos_enu_m=(0.0, 0.0, 1.0))
        cmd = Command(quat_wxyz=self.quat, thrust_n=10.0, body_rate_ff_flu_rad_s=self.ff)
        return ModeStep(state.t_s, "setup", ref, cmd, False, False, "")


@pytest.mark.parametrize("gains", GAINS)
def test_a_setpoint_that_stands_still_goes_out_as_asked_for_any_gain(gains):
    from companion.model.state import CargoState

    pitch = math.radians(23.6)
    q = Quaternion.from_euler_zyx(0.0, pitch, 0.0).as_tuple()
    # the designed feed-forward of the real PX4 flight: it would rotate the setpoint back by
    # ω/K = 22.7° at K = 4 (and by a third of that at K = 12)
    ff = (0.0, -math.radians(22.7) * 4.0, 0.0)
    step = MissionStep(_StillMachine(q, ff), b.ThrustMapper(1.0, 0.5, 9.81), lead_gains=gains)
    out = None
    for i in range(50):
        z = (0.0, 0.0, 0.0)
        state = CargoState(0.01 * i, (0.0, 0.0, 1.0), z, (1.0, 0.0, 0.0, 0.0), z, (0.0, 0.0, 0.0), z)
        out = step.step(state)
    assert out is not None
    sent = b.quat_ned_frd_to_enu_flu(out.setpoint.quat_ned_frd_wxyz)
    assert math.degrees(_angle(q, sent)) < 0.01  # the 23.6° go out, none of it cancelled


@pytest.mark.parametrize("gains", GAINS)
# rates whose lead ω/K stays under the cap (0.05 rad) down to K = 4
@pytest.mark.parametrize("omega", [(0.15, 0.0, 0.0), (0.0, -0.18, 0.0), (0.1, 0.1, 0.05)])
def test_a_moving_setpoint_reaches_px4s_p_law_as_its_rate(gains, omega):
    """Setpoint turning at ω (body axes): PX4 fed the lead setpoint commands K e + ω."""
    lead = b.SetpointRateLead(gains)
    q0 = Quaternion.from_euler_zyx(0.3, 0.1, -0.05)
    dt = 0.01
    qd = q0
    for i in range(100):  # 1 s: the low-pass (50 ms) has settled
        qd = q0 * Quaternion.from_rotation_vector(tuple(w * dt * i for w in omega))
        q_led = lead.lead(qd.as_tuple(), dt * i)
    q_vehicle = (qd * Quaternion.from_rotation_vector((0.02, -0.01, 0.01))).as_tuple()  # lagging a little
    g = _px4(gains)
    plain = attitude_rate_setpoint(q_vehicle, qd.as_tuple(), g)
    led = attitude_rate_setpoint(q_vehicle, q_led, g)
    got = tuple(led[i] - plain[i] for i in range(3))
    # first order: roll/pitch exact, yaw through PX4's yaw weighting
    for gi, wi in zip(got, omega, strict=True):
        assert gi == pytest.approx(wi, abs=0.02 + 0.15 * max(map(abs, omega)))


def test_the_lead_angle_is_capped_and_a_gap_restarts_it():
    lead = b.SetpointRateLead(PX4_DEFAULTS)
    q0 = Quaternion.identity()
    for i in range(50):  # 20 rad/s about body x: ω/K = 3 rad, far over the cap
        q = (q0 * Quaternion.from_rotation_vector((0.2 * (i % 10), 0.0, 0.0))).as_tuple()
        out = lead.lead(q, 0.01 * i)
        assert _angle(q, out) <= b.LEAD_MAX_RAD + 1e-9
    q = (1.0, 0.0, 0.0, 0.0)
    lead2 = b.SetpointRateLead(PX4_DEFAULTS)
    lead2.lead(q, 0.0)
    moved = Quaternion.from_rotation_vector((0.01, 0.0, 0.0)).as_tuple()
    assert _angle(moved, lead2.lead(moved, 0.01)) > 0.0
    # a blackout longer than max_gap_s: the next sample has no lead, whatever moved meanwhile
    far = Quaternion.from_rotation_vector((0.3, 0.0, 0.0)).as_tuple()
    assert lead2.lead(far, 0.01 + 2 * b.LEAD_MAX_GAP_S) == b.normalize_quat(far)
    with pytest.raises(ValueError, match="positive"):
        b.SetpointRateLead((0.0, 6.5, 2.8))


@pytest.mark.parametrize("k", [4.0, 6.5, 12.0])
def test_paper_sim1_flies_on_a_stand_in_with_the_autopilots_gain(k):
    """The stand-in's attitude P at K (PX4's stock 4 of the issue, its default 6.5, ours 12),
    the lead with the same K: the mission completes (with the designed feed-forward as lead it
    timed out in Setup at K = 4)."""
    import numpy as np

    from companion.logs.summary import track_metrics
    from companion.mission.load import load_mission
    from companion.offline.closed_loop import build_closed_loop
    from companion.offline.loop import run_loop
    from companion.offline.measure import cargo_state_from_plant

    m = load_mission("config/missions/paper_sim1.yaml")

    built = build_closed_loop(m, controller=None, plant_params=None, disturbance=None,
                              rng=np.random.default_rng(0), attitude_path="attitude", physics_dt_s=None)
    inner = built.actuator.inner  # type: ignore[attr-defined]
    inner.gains = dataclasses.replace(inner.gains, MC_ROLL_P=k, MC_PITCH_P=k)
    built.stepper.lead_gains = (k, k, float(inner.gains.MC_YAW_P))
    out = run_loop(built.stepper, built.actuator, lambda: cargo_state_from_plant(built.plant.state),
                   control_dt_s=built.control_dt_s, max_time_s=built.max_time_s)
    assert out.completed, out.reason
    tr = track_metrics(out.rows)
    assert tr["load_pos_err_rms_m"] < 0.05  # the mission's own 5 cm (measured 0.015-0.020 m)
