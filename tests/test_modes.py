"""Mode machine: order of modes, no chatter under noise, timeouts and aborts, continuity.

The machine is driven by a small kinematic world written here (no real controller, no
physics): the UAV follows the reference (UAV target, or load target + l e3) through a
first-order lag; the load hangs l below the UAV when that is above the ground and otherwise
rests where it is. A trivial controller conforming to companion.control.base.Controller
returns a fixed thrust, so the machine is tested on its own.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from companion.control.base import Controller, ControllerSet
from companion.flight.guards import DwellGuard, Fluctuation
from companion.flight.mode_state import (
    DONE,
    HOLD,
    HOVER,
    LAND,
    LOWER,
    PULL,
    RAISE,
    RELEASE,
    SETDOWN,
    SETUP,
    TRACK,
)
from companion.flight.modes import ModeMachine
from companion.mission.load import mission_from_text
from companion.model.state import CargoState, Command, Reference
from companion.offline.measure import cargo_state_from_plant

DT = 0.01
L = 0.3


class FixedThrust:
    """Trivial controller: level attitude, a fixed thrust; remembers what it was asked."""

    def __init__(self, name: str, thrust_n: float) -> None:
        self.name = name
        self.thrust_n = thrust_n
        self.calls = 0
        self.resets = 0
        self.targets: set[str] = set()

    def reset(self) -> None:
        self.resets += 1

    def update(self, state: CargoState, ref: Reference) -> Command:
        self.calls += 1
        self.targets.add(ref.target)
        return Command(quat_wxyz=(1.0, 0.0, 0.0, 0.0), thrust_n=self.thrust_n)


def controllers(load_thrust_n: float = 0.75 * 9.81) -> tuple[ControllerSet, FixedThrust, FixedThrust]:
    pose, load = FixedThrust("pose", 0.7 * 9.81), FixedThrust("load", load_thrust_n)
    assert isinstance(pose, Controller)
    return ControllerSet("trivial", pose, load), pose, load


class World:
    """Kinematic stand-in for the plant (see the module docstring)."""

    def __init__(self, tau_s: float = 0.05, glued_load: bool = False, frozen_uav: bool = False) -> None:
        self.uav = np.array([L / 2, 0.0, 0.0])
        self.load = np.zeros(3)
        self.uav_v = np.zeros(3)
        self.load_v = np.zeros(3)
        self.tau = tau_s
        self.glued = glued_load
        self.frozen = frozen_uav
        self.t = 0.0
        self.cable_cut_at: float | None = None
        self.spike_next_m = 0.0  # added once to the next measured load height
        self.tilted_until_s = -1.0  # the measured attitude reads 10° of roll until then

    def state(
        self, rng: np.random.Generator | None = None, sigma_p: float = 0.0, sigma_v: float = 0.0
    ) -> CargoState:
        def n(v, s):
            return tuple(float(x) for x in (v + (rng.normal(0, s, 3) if rng is not None and s > 0 else 0)))

        load = n(self.load, sigma_p)
        if self.spike_next_m:
            load = (load[0], load[1], load[2] + self.spike_next_m)
            self.spike_next_m = 0.0
        return CargoState(
            self.t,
            n(self.uav, sigma_p),
            n(self.uav_v, sigma_v),
            (math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0, 0.0)
            if self.t < self.tilted_until_s
            else (1.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            load,
            n(self.load_v, sigma_v),
        )

    def advance(self, ref: Reference) -> None:
        goal = np.array(ref.pos_enu_m) + (np.array([0, 0, L]) if ref.target == "load" else 0.0)
        old_u, old_l = self.uav.copy(), self.load.copy()
        if not self.frozen:
            self.uav = self.uav + (goal - self.uav) * min(1.0, DT / self.tau)
        self.uav[2] = max(self.uav[2], 0.0)
        if self.glued:  # the load cannot leave the ground: the cable holds the UAV down
            d = self.uav - self.load
            if np.linalg.norm(d) > L:
                self.uav = self.load + d / np.linalg.norm(d) * L
        elif self.cable_cut_at is not None and self.t >= self.cable_cut_at:
            self.load = self.uav - np.array([0, 0, L - 0.1])  # cable 10 cm short of straight: slack
        elif self.uav[2] - L > 0.0:
            self.load = self.uav - np.array([0, 0, L])
        else:
            # on the ground: dragged only if the cable is stretched
            d = self.uav - self.load
            if np.linalg.norm(d) > L:
                self.load = self.uav - d / np.linalg.norm(d) * L
                self.load[2] = 0.0
        self.uav_v = (self.uav - old_u) / DT
        self.load_v = (self.load - old_l) / DT
        self.t = round(self.t + DT, 9)


def run(
    machine: ModeMachine,
    world: World,
    t_max: float,
    rng=None,
    sigma_p=0.0,
    sigma_v=0.0,
    hook=None,
    measured=None,
):
    steps = []
    while world.t < t_max:
        state = world.state(rng, sigma_p, sigma_v)
        if measured is not None:
            measured.append(state)
        st = machine.step(state)
        steps.append(st)
        if hook is not None:
            hook(world, machine)
        if st.done:
            break
        world.advance(st.reference)
    return steps


PAPER = """
name: t
phases:
  setup: {target_enu_m: [0, 0, 0.3], duration_s: 2.0}
  raise: {height_m: 0.9, duration_s: 3.0}
  track: {trajectory: {type: paper_table1}}
  hold: {duration_s: 1.0}
"""

DELIVERY = (
    PAPER
    + """
  lower: {height_m: 0.05, speed_m_s: 0.3}
  set_down: {speed_m_s: 0.1, slack_m: 0.1}
  release: {duration_s: 0.5}
  land: {speed_m_s: 0.3}
"""
)


def machine(text: str = PAPER, load_thrust_n: float = 0.75 * 9.81):
    m = mission_from_text(text)
    # the stand-in worlds are kinematic: the load snaps under the UAV when it lifts or the cable is
    # cut, a velocity spike of several m/s that the envelope's load speed limit (rightly) rejects;
    # these tests are about the guards, so the speed limit is out of their way (the envelope is
    # tested in test_app_failsafe.py::test_limits and below with the geofence)
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    cs, pose, load = controllers(load_thrust_n)
    return ModeMachine(m, cs, m.params), pose, load


def modes_of(mm: ModeMachine) -> list[str]:
    return [tr.to_mode for tr in mm.transitions]


def test_paper_order_and_controllers():
    mm, pose, load = machine()
    steps = run(mm, World(), 40.0)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE]
    assert steps[-1].done and not steps[-1].aborted
    assert pose.targets == {"uav"} and load.targets == {"load"}
    # the taut phases use the load controller, Setup the pose controller
    by_mode = {st.mode: st.reference.target for st in steps}
    assert by_mode[SETUP] == "uav" and by_mode[RAISE] == "load" and by_mode[TRACK] == "load"
    tr = {t.to_mode: t.t_s for t in mm.transitions}
    # the kinematic world converges just after the 2 s move, dwell 0.2 s; Pull is one dwell long
    assert 2.0 < tr[PULL] < 3.0
    assert tr[RAISE] - tr[PULL] == pytest.approx(0.05, abs=0.011)
    assert tr[TRACK] - tr[RAISE] == pytest.approx(3.0, abs=0.011)
    assert tr[HOLD] - tr[TRACK] == pytest.approx(6.0, abs=0.011)
    # Track starts where Raise ended (load at 0.9 m) and ends 12/π, 6/π, 3/π further
    end = steps[-1].reference.pos_enu_m
    np.testing.assert_allclose(end, [12 / math.pi, 6 / math.pi, 0.9 + 3 / math.pi], atol=1e-9)


def implied_uav(ref: Reference) -> np.ndarray:
    return np.array(ref.pos_enu_m) + (np.array([0, 0, L]) if ref.target == "load" else 0.0)


def test_delivery_order_and_continuity():
    mm, _pose, _load = machine(DELIVERY)
    world = World()
    steps = run(mm, world, 80.0)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, LOWER, SETDOWN, RELEASE, LAND, DONE]
    assert steps[-1].done and not steps[-1].aborted
    assert steps[-1].command.thrust_n == 0.0  # idle on the ground once landed
    # references continuous: the implied UAV reference never jumps more than max speed × dt
    jumps = [
        np.linalg.norm(implied_uav(b.reference) - implied_uav(a.reference))
        for a, b in itertools.pairwise(steps)
    ]
    assert max(jumps) < 1.2 * DT
    # landed beside the load, within the cable's reach, on the ground
    assert world.uav[2] < 0.03 and world.load[2] < 1e-3
    np.testing.assert_allclose(world.uav[:2] - world.load[:2], [L / 2, 0.0], atol=0.02)
    assert np.linalg.norm(world.uav - world.load) < L
    # the load was set down where the carry ended
    np.testing.assert_allclose(world.load[:2], [12 / math.pi, 6 / math.pi], atol=1e-6)


def test_guards_do_not_chatter_under_noise():
    """Seeded noise on every measured position (5 mm) and velocity (2 cm/s): same order, no abort,
    no repeated mode, although the raw guard conditions flip many times."""
    sigma_p = 0.005
    rng = np.random.default_rng(12345)
    mm, _, _ = machine(DELIVERY)
    measured: list[CargoState] = []
    steps = run(mm, World(), 80.0, rng, sigma_p, 0.02, measured=measured)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, LOWER, SETDOWN, RELEASE, LAND, DONE]
    assert not steps[-1].aborted
    # the measured cable length does cross 1 cm short of straight many times in the taut modes
    short = [
        np.linalg.norm(np.subtract(s.uav_pos_enu_m, s.load_pos_enu_m)) < L - 0.01
        for s, st in zip(measured, steps)
        if st.mode in (TRACK, HOLD)
    ]
    flips = sum(a != b for a, b in itertools.pairwise(short))
    assert flips > 10
    # and the Setup guard's raw condition (error ≤ 3 cm, speed ≤ 5 cm/s) flickers while it converges
    setup_ok = [
        np.linalg.norm(s.uav_vel_enu_m_s) <= 0.05 for s, st in zip(measured, steps) if st.mode == SETUP
    ]
    assert sum(a != b for a, b in itertools.pairwise(setup_ok)) > 4


def test_dwell_guard_hysteresis():
    rng = np.random.default_rng(7)
    tol = 0.02
    g = DwellGuard(0.2)
    fired_at = None
    resets = 0
    prev = None
    for k in range(200):
        t = k * 0.01
        err = 0.015 + rng.normal(0, 0.006)  # straddles tol, stays within 1.5 tol almost always
        fired = g.update(t, err <= tol, err <= 1.5 * tol)
        if prev is not None and g.since is None:
            resets += 1
        prev = g.since
        if fired and fired_at is None:
            fired_at = t
    assert fired_at is not None and fired_at < 0.5
    # without hysteresis the same signal resets the timer over and over
    g2, rng2, started = DwellGuard(0.2), np.random.default_rng(7), 0
    for k in range(200):
        err = 0.015 + rng2.normal(0, 0.006)
        was = g2.since
        g2.update(k * 0.01, err <= tol, err <= tol)
        if was is None and g2.since is not None:
            started += 1
    assert started > 5


def test_setup_timeout_lands():
    text = PAPER.replace("duration_s: 2.0}", "duration_s: 2.0, timeout_s: 1.0}")
    mm, _, _ = machine(text)
    steps = run(mm, World(frozen_uav=True), 20.0)
    assert modes_of(mm)[:2] == [SETUP, LAND]
    land = mm.transitions[1]
    assert land.t_s == pytest.approx(3.0, abs=0.011) and "Setup timed out" in land.reason
    assert steps[-1].aborted


def test_pull_thrust_insufficient_sets_down():
    mm, _, _ = machine(DELIVERY, load_thrust_n=0.5 * 0.7 * 9.81)  # never reaches m_v g
    steps = run(mm, World(), 40.0)
    assert modes_of(mm)[:3] == [SETUP, PULL, SETDOWN]
    assert "Pull timed out" in mm.transitions[2].reason
    assert mm.transitions[2].t_s - mm.transitions[1].t_s == pytest.approx(3.0, abs=0.011)
    assert modes_of(mm)[-3:] == [RELEASE, LAND, DONE] and steps[-1].aborted


def test_load_stuck_on_ground_aborts_raise():
    mm, _, _ = machine(PAPER)
    steps = run(mm, World(glued_load=True), 40.0)
    assert modes_of(mm)[:4] == [SETUP, PULL, RAISE, SETDOWN]
    tr = mm.transitions[3]
    assert "did not leave the ground" in tr.reason
    assert tr.t_s - mm.transitions[2].t_s == pytest.approx(2.0, abs=0.011)
    assert steps[-1].done and steps[-1].aborted and modes_of(mm)[-1] == DONE


def test_tension_lost_in_track_hovers_and_lands():
    mm, _, _ = machine(PAPER)
    world = World()

    def hook(w, m):
        if m.mode == TRACK and w.cable_cut_at is None:
            w.cable_cut_at = w.t + 1.0

    steps = run(mm, world, 40.0, hook=hook)
    # the load still hangs after the hover: set it down, then land beside it
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOVER, SETDOWN, RELEASE, LAND, DONE]
    hover = mm.transitions[4]
    assert "tension lost" in hover.reason
    # fires one dwell (0.15 s) after the cable is short by more than 3 cm, not at the first sample
    assert hover.t_s - world.cable_cut_at < 0.6
    assert steps[-1].aborted


def test_single_noisy_slack_sample_does_not_abort():
    mm, _, _ = machine(PAPER)
    world = World()
    hits = []

    def hook(w, m):
        # one sample in ten during Track reads the load 5 cm closer than it is
        if m.mode == TRACK and round(w.t / DT) % 10 == 0:
            w.spike_next_m = 0.05
            hits.append(w.t)

    steps = run(mm, world, 40.0, hook=hook)
    assert hits and modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE] and not steps[-1].aborted


def test_request_abort_and_limits():
    mm, _, _ = machine(PAPER)
    world = World()

    def hook(w, m):
        if w.t > 9.0:
            m.request_abort("telemetry timeout")

    steps = run(mm, world, 40.0, hook=hook)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOVER, SETDOWN, RELEASE, LAND, DONE]
    assert mm.transitions[4].reason == "abort: telemetry timeout" and steps[-1].aborted
    # requests repeated every cycle (as a failsafe does) do not restart the abort path
    assert [t.to_mode for t in mm.transitions].count(HOVER) == 1
    # the hover reference is where the UAV was measured
    hover_steps = [s for s in steps if s.mode == HOVER]
    assert hover_steps[0].reference.target == "uav"

    fence = PAPER + "limits: {geofence: {min_enu_m: [-1, -1, -0.5], max_enu_m: [2, 5, 5]}}\n"
    mm2, _, _ = machine(fence)
    run(mm2, World(), 40.0)
    assert modes_of(mm2)[:5] == [SETUP, PULL, RAISE, TRACK, HOVER]
    assert "geofence" in mm2.transitions[4].reason


@pytest.mark.parametrize(
    "name,expected",
    [
        ("paper_sim1", [SETUP, PULL, RAISE, TRACK, HOLD, DONE]),
        ("paper_sim1_literal", [SETUP, PULL, RAISE, TRACK, HOLD, DONE]),
        ("delivery", [SETUP, PULL, RAISE, TRACK, HOLD, LOWER, SETDOWN, RELEASE, LAND, DONE]),
        ("circle", [SETUP, PULL, RAISE, TRACK, HOLD, DONE]),
        ("lemniscate", [SETUP, PULL, RAISE, TRACK, HOLD, DONE]),
    ],
)
def test_shipped_missions_mode_order(name, expected):
    from pathlib import Path

    from companion.mission.load import load_mission

    m = load_mission(Path(__file__).resolve().parent.parent / "config" / "missions" / f"{name}.yaml")
    cs, _, _ = controllers()
    mm = ModeMachine(m, cs, m.params)
    steps = run(mm, World(tau_s=0.2), m.sim.duration_max_s)  # slow enough for the step Setup of literal
    assert modes_of(mm) == expected and steps[-1].done and not steps[-1].aborted
    # the yaw reference never steps (tangent-yaw trajectories are blended in) and its rate is
    # consistent with it
    for a, b in itertools.pairwise(steps):
        dyaw = math.remainder(b.reference.yaw_rad - a.reference.yaw_rad, 2 * math.pi)
        assert abs(dyaw - 0.5 * DT * (a.reference.yaw_rate_rad_s + b.reference.yaw_rate_rad_s)) < 2e-3, b.t_s


def test_setup_waits_for_attitude():
    """Position converged at 2.2 s, but the attitude reads 10° until 4 s: Pull only after that."""
    mm, _, _ = machine()
    world = World()
    world.tilted_until_s = 4.0
    run(mm, world, 8.0)
    pull = mm.transitions[1]
    assert pull.to_mode == PULL and pull.t_s == pytest.approx(4.2, abs=0.011)
    assert "attitude 0.0°" in pull.reason


def test_too_heavy_load_on_the_plant_sets_down_and_lands():
    """Integration: the real DQ controllers on sitl_sim's plant (torque path, thrust clamped at
    the rotors' maximum) with a 2.5 kg load the UAV cannot lift: Raise aborts 2 s in, the UAV
    sets down, releases and lands beside the load; the load never left the ground."""
    import dataclasses
    from pathlib import Path

    from companion.control.factory import make_controller_set
    from companion.mission.load import load_mission
    from sitl_sim.plant.physics import Plant

    m = load_mission(Path(__file__).resolve().parent.parent / "config" / "missions" / "paper_sim1.yaml")
    mm = ModeMachine(m, make_controller_set("dq", m.params, m.controller.gains_for("dq")), m.params)
    heavy = dataclasses.replace(m.vehicle, m_l_kg=2.5)
    plant = Plant(heavy, 0.001)
    plant.set_state(uav_pos_enu_m=m.scenario.uav_pos_enu_m, load_pos_enu_m=m.scenario.load_pos_enu_m)
    max_load_z = 0.0
    while plant.t_s < 30.0:
        s = cargo_state_from_plant(plant.state)
        st = mm.step(s)
        max_load_z = max(max_load_z, s.load_pos_enu_m[2])
        if st.done:
            break
        plant.step_wrench(min(st.command.thrust_n, heavy.max_total_thrust_n), st.command.torque_flu_nm, 10)
    assert modes_of(mm) == [SETUP, PULL, RAISE, SETDOWN, RELEASE, LAND, DONE]
    raise_t, abort = mm.transitions[2].t_s, mm.transitions[3]
    assert abort.t_s - raise_t == pytest.approx(2.0, abs=0.011) and "did not leave the ground" in abort.reason
    assert st.done and st.aborted and max_load_z < 1e-6
    ps = plant.state
    assert ps.uav_pos_enu_m[2] < 0.03
    assert math.dist(ps.uav_pos_enu_m, ps.load_pos_enu_m) < m.params.cable_length_m


def test_cable_cut_in_track_on_the_plant_hovers_and_lands():
    """Integration: the cable snaps 2 s into Track (sitl_sim Plant.cut_cable). The load falls; the
    machine sees the cable short for the dwell, hovers, and lands (the load already lies on the
    ground, so no set-down)."""
    from pathlib import Path

    from companion.control.factory import make_controller_set
    from companion.mission.load import load_mission
    from sitl_sim.plant.physics import Plant

    m = load_mission(Path(__file__).resolve().parent.parent / "config" / "missions" / "paper_sim1.yaml")
    mm = ModeMachine(m, make_controller_set("dq", m.params, m.controller.gains_for("dq")), m.params)
    plant = Plant(m.vehicle, 0.001)
    plant.set_state(uav_pos_enu_m=m.scenario.uav_pos_enu_m, load_pos_enu_m=m.scenario.load_pos_enu_m)
    cut_at = None
    while plant.t_s < 40.0:
        s = cargo_state_from_plant(plant.state)
        st = mm.step(s)
        if st.mode == TRACK and cut_at is None and s.t_s >= mm.transitions[-1].t_s + 2.0:
            plant.cut_cable()
            cut_at = s.t_s
        if st.done:
            break
        plant.step_wrench(st.command.thrust_n, st.command.torque_flu_nm, 10)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOVER, LAND, DONE]
    hover = mm.transitions[4]
    assert "tension lost" in hover.reason and 0.0 < hover.t_s - cut_at < 0.5
    assert st.done and st.aborted and plant.state.uav_pos_enu_m[2] < 0.03


# ---------------------------------------------------------------------------------------------
# Robust guards: disturbance and model error must not stop the mission; real failures still do


class WanderWorld(World):
    """The kinematic world with what a disturbed, mis-modelled UAV does: it settles `sag_m` below
    its reference (heavier than the controller's nominal mass) and wanders horizontally about it
    (an Ornstein-Uhlenbeck offset, σ `wander_m`, time constant 0.5 s, seeded, smoothed by a 0.3 s
    lag so its speed is that of a flying UAV, ≈ 5–10 cm/s) — as the DQ pose loop does under the
    Monte Carlo disturbance through the inner loop (error 4–11 cm, speed 2–10 cm/s measured).
    `offset_m` adds a fixed horizontal offset (a UAV that cannot reach its target)."""

    def __init__(self, seed: int, wander_m: float = 0.04, sag_m: float = 0.027, offset_m: float = 0.0):
        super().__init__()
        self.rng = np.random.default_rng(seed)
        self.wander_m, self.sag_m, self.offset_m = wander_m, sag_m, offset_m
        self.w = self.rng.normal(0.0, wander_m, 2)
        self.w_smooth = self.w.copy()
        self.a = math.exp(-DT / 0.5)

    def advance(self, ref: Reference) -> None:
        import dataclasses

        self.w = self.a * self.w + self.wander_m * math.sqrt(1 - self.a**2) * self.rng.normal(0.0, 1.0, 2)
        p = ref.pos_enu_m
        self.w_smooth = self.w_smooth + (self.w - self.w_smooth) * (DT / 0.3)
        w = self.w_smooth
        shifted = (p[0] + w[0] + self.offset_m, p[1] + w[1], p[2] - self.sag_m)
        super().advance(dataclasses.replace(ref, pos_enu_m=shifted))


# the guard of the first version: 2 cm of cable tolerance on the nominal l, the position and
# speed tolerances fixed, no cable-angle check, no retry
STRICT = PAPER.replace(
    "setup: {target_enu_m: [0, 0, 0.3], duration_s: 2.0}",
    "setup: {target_enu_m: [0, 0, 0.3], duration_s: 2.0, cable_tol_rel: 0.0, noise_k: 0.0, "
    "swing_tol_deg: 90.0}\n  pull: {retries: 0}",
)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_wandering_sagging_uav_starts_the_lift(seed):
    """A UAV that sags 2.7 cm (heavier than nominal) and wanders 4 cm (σ) under a disturbance,
    measured with 3 mm / 2 cm/s noise: the strict guard times Setup out; the robust one lifts
    and completes, and its Pull starts with the cable straight within 3 cm and near vertical."""
    strict, _, _ = machine(STRICT)
    run(strict, WanderWorld(seed), 40.0, np.random.default_rng(seed), 0.003, 0.02)
    assert modes_of(strict)[:2] == [SETUP, LAND] and "Setup timed out" in strict.transitions[1].reason

    mm, _, _ = machine(PAPER)
    measured: list[CargoState] = []
    steps = run(mm, WanderWorld(seed), 40.0, np.random.default_rng(seed), 0.003, 0.02, measured=measured)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE] and not steps[-1].aborted
    t_pull = mm.transitions[1].t_s
    s = next(x for x in measured if x.t_s == t_pull)
    dv = np.subtract(s.uav_pos_enu_m, s.load_pos_enu_m)
    assert np.linalg.norm(dv) >= L - 0.03 - 1e-9
    assert math.degrees(math.acos(dv[2] / np.linalg.norm(dv))) <= 15.0 + 1e-9  # swing tol × hysteresis


def test_setup_tolerance_widens_with_the_measured_fluctuation_only():
    """Without wander the Setup guard keeps the given 3 cm: a UAV that settles 5 cm off its target
    (steady, no fluctuation) times out; with a 4 cm wander about the same offset it does not."""
    mm, _, _ = machine(PAPER)
    run(mm, WanderWorld(4, wander_m=0.0, sag_m=0.0, offset_m=0.05), 40.0)
    assert modes_of(mm)[:2] == [SETUP, LAND] and "Setup timed out" in mm.transitions[1].reason
    mm2, _, _ = machine(PAPER)
    run(mm2, WanderWorld(4, wander_m=0.04, sag_m=0.0, offset_m=0.05), 40.0)
    assert modes_of(mm2)[:3] == [SETUP, PULL, RAISE]


def test_uav_that_cannot_reach_its_target_still_times_out_under_disturbance():
    """A real failure: the UAV settles 0.2 m beside its target (beyond the cap, l/2 = 0.15 m),
    wandering and measured with noise: Setup times out and the machine lands, aborted."""
    mm, _, _ = machine(PAPER)
    steps = run(mm, WanderWorld(5, offset_m=0.2), 40.0, np.random.default_rng(5), 0.003, 0.02)
    assert modes_of(mm)[:2] == [SETUP, LAND] and "Setup timed out" in mm.transitions[1].reason
    assert steps[-1].aborted


class SinkInPull(World):
    """In the first `times` Pulls the UAV sinks at 0.3 m/s instead of pulling (a load controller
    on a cable that went slack): the machine must notice and go back to Setup."""

    def __init__(self, times: int) -> None:
        super().__init__()
        self.times = times
        self.mm: ModeMachine | None = None

    def advance(self, ref: Reference) -> None:
        assert self.mm is not None
        pulls = modes_of(self.mm).count(PULL)
        if self.mm.mode == PULL and pulls <= self.times:
            self.uav_v = np.array([0.0, 0.0, -0.3])
            self.uav = self.uav + self.uav_v * DT
            self.load_v = np.zeros(3)
            self.t = round(self.t + DT, 9)
        else:
            super().advance(ref)


def test_pull_sinking_goes_back_to_setup_then_completes():
    mm, _, _ = machine(PAPER)
    world = SinkInPull(times=1)
    world.mm = mm
    measured: list[CargoState] = []
    steps = run(mm, world, 40.0, measured=measured)
    assert modes_of(mm) == [SETUP, PULL, SETUP, PULL, RAISE, TRACK, HOLD, DONE]
    back = mm.transitions[2]
    assert "sinking" in back.reason and "retry 1 of 2" in back.reason
    assert back.t_s - mm.transitions[1].t_s < 0.3  # caught within a few samples
    assert not steps[-1].aborted
    # the retry's move starts where the UAV was measured and ends one cable length above the load
    i = next(k for k, st in enumerate(steps) if st.t_s == back.t_s)
    assert steps[i].mode == SETUP
    np.testing.assert_allclose(steps[i].reference.pos_enu_m, measured[i].uav_pos_enu_m, atol=1e-9)
    last = max(k for k, st in enumerate(steps) if st.mode == SETUP)
    np.testing.assert_allclose(
        steps[last].reference.pos_enu_m, np.add(measured[i].load_pos_enu_m, [0.0, 0.0, L]), atol=1e-9
    )


def test_pull_that_keeps_sinking_aborts_after_the_retries():
    mm, _, _ = machine(PAPER)
    world = SinkInPull(times=99)
    world.mm = mm
    steps = run(mm, world, 60.0)
    assert modes_of(mm)[:7] == [SETUP, PULL, SETUP, PULL, SETUP, PULL, SETDOWN]
    assert "after 2 retries" in mm.transitions[6].reason
    assert steps[-1].done and steps[-1].aborted


def test_disturbed_perturbed_plant_run_that_failed_setup_completes():
    """Integration on sitl_sim's plant through the PX4-like inner loop: Monte Carlo draw 23 of
    `montecarlo paper_sim1.yaml --seed 1 --runs 100` (plant m_v 0.693 kg, l 0.295 m, OU force
    0.1 N / torque 0.002 N m) timed Setup out with the first guard (error 0.10 m at the timeout,
    docs/results.md); with the robust guard it lifts and tracks."""
    from pathlib import Path

    from companion.mission.load import load_mission
    from companion.offline import montecarlo as mc
    from companion.offline.simulate import simulate

    m = load_mission(Path(__file__).resolve().parent.parent / "config" / "missions" / "paper_sim1.yaml")
    dm = m.montecarlo.disturbance
    rng = mc.run_generator(1, 23, 100)
    plant = mc.perturb_params(mc._nominal_plant(m), rng, 35.0, m.montecarlo.perturb)
    assert plant.m_v_kg == pytest.approx(0.6931, abs=1e-4)
    assert plant.cable_length_m == pytest.approx(0.2950, abs=1e-4)
    dist = mc.make_disturbance(dm.model, dm.force_sigma_n, dm.torque_sigma_nm, dm.tau_s, 0.01, rng)
    res = simulate(m, "dq", seed=int(rng.integers(0, 2**31)), attitude_path="inner_loop", plant_params=plant,
                   disturbance=dist, out_dir=None, stop_after_mode="Track", stop_on_abort=True,
                   row_fn=mc.mc_row)
    assert [tr.to_mode for tr in res.transitions][:5] == ["Setup", "Pull", "Raise", "Track", "Hold"]
    assert res.summary["completed"], res.summary["reason"]


def test_fluctuation_measures_spread_not_offset():
    f = Fluctuation(1.0)
    for k in range(500):  # a steady 5 cm offset: no spread
        f.update(k * DT, (0.05, 0.0, 0.0))
    assert f.sigma == 0.0 and f.mean == pytest.approx((0.05, 0.0, 0.0))
    rng = np.random.default_rng(3)
    g = Fluctuation(1.0)
    est = []
    for k in range(3000):  # 1 cm white noise per axis about the same offset: σ of the vector √3 cm
        g.update(k * DT, tuple(float(v) for v in np.array([0.05, 0.0, 0.0]) + rng.normal(0.0, 0.01, 3)))
        if k > 500:
            est.append(g.sigma)
    assert np.mean(est) == pytest.approx(0.01 * math.sqrt(3), rel=0.1)
    g.reset()
    assert g.sigma == 0.0 and g.update(0.0, (1.0, 2.0, 3.0)) == 0.0


def test_too_heavy_load_is_still_caught_under_disturbance():
    """The robust guard does not hide a real failure: the same disturbed, perturbed plant as
    above (draw 23) through the inner loop, with a 2.5 kg load: Raise aborts 2 s in (the load
    never rises), the UAV sets it down, releases it and lands; the run is not completed."""
    import dataclasses
    from pathlib import Path

    from companion.mission.load import load_mission
    from companion.offline import montecarlo as mc
    from companion.offline.simulate import simulate

    m = load_mission(Path(__file__).resolve().parent.parent / "config" / "missions" / "paper_sim1.yaml")
    dm = m.montecarlo.disturbance
    rng = mc.run_generator(1, 23, 100)
    plant = dataclasses.replace(mc.perturb_params(mc._nominal_plant(m), rng, 35.0, m.montecarlo.perturb),
                                m_l_kg=2.5)
    dist = mc.make_disturbance(dm.model, dm.force_sigma_n, dm.torque_sigma_nm, dm.tau_s, 0.01, rng)
    res = simulate(m, "dq", seed=1, attitude_path="inner_loop", plant_params=plant, disturbance=dist,
                   out_dir=None)
    assert [tr.to_mode for tr in res.transitions] == [SETUP, PULL, RAISE, SETDOWN, RELEASE, LAND, DONE]
    abort = res.transitions[3]
    assert "did not leave the ground" in abort.reason
    assert abort.t_s - res.transitions[2].t_s == pytest.approx(2.0, abs=0.011)
    assert not res.summary["completed"]


def test_setup_follows_a_dragged_load():
    """The load is dragged 10 cm during the Setup move (a taut, tilted cable pulling it over the
    ground): the cable would stay 18° off vertical over the old target, so without re-targeting
    Setup times out; with it the target moves over the load (no mode transition) and the lift
    starts there."""

    def drag(w, m):  # the load lies 10 cm over from 1 s on, as long as the machine is in Setup
        if w.t >= 1.0 - 1e-9 and m.mode == SETUP:
            w.load = np.array([0.1, 0.0, 0.0])
            w.load_v = np.zeros(3)

    stuck, _, _ = machine(PAPER.replace("duration_s: 2.0}", "duration_s: 2.0, retargets: 0}", 1))
    run(stuck, World(), 40.0, hook=drag)
    assert modes_of(stuck)[:2] == [SETUP, LAND] and "swing 1" in stuck.transitions[1].reason

    mm, _, _ = machine(PAPER)
    world = World()
    measured: list[CargoState] = []
    steps = run(mm, world, 40.0, hook=drag, measured=measured)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE] and not steps[-1].aborted
    pull = mm.transitions[1]
    assert "target moved 1× over the dragged load" in pull.reason
    i = next(k for k, st in enumerate(steps) if st.t_s == pull.t_s)
    # Pull starts with the UAV over the load, the Setup reference having moved with no jump
    assert math.dist(measured[i].uav_pos_enu_m[:2], measured[i].load_pos_enu_m[:2]) < 0.03
    jumps = [math.dist(a.reference.pos_enu_m, b.reference.pos_enu_m)
             for a, b in itertools.pairwise(steps[:i])]  # Setup steps (Pull switches to a load reference)
    assert max(jumps) < 0.6 * DT  # below the Setup move's and the re-target's peak speeds


# ---------------------------------------------------------------------------------------------
# off-nominal lifts (issue 10): Setup over the measured load, the abort's cause as the reason,
# the Track/Hold error limit, the load's weight at the hand-over, slack recovery, the plan the
# preview sees


@pytest.mark.parametrize("load_xy", [(0.3, 0.0), (3.0, -2.0)])
def test_setup_aims_over_the_measured_load_and_never_drags_it(load_xy):
    # the mission expects the load at the origin (its Setup target is above it); it lies elsewhere
    mm, _, _ = machine()
    w = World()
    w.load = np.array([load_xy[0], load_xy[1], 0.0])
    w.uav = w.load + np.array([0.15, 0.0, 0.0])
    loads: list[np.ndarray] = []

    def hook(world, m):
        if m.mode in (SETUP, PULL):
            loads.append(world.load.copy())

    steps = run(mm, w, 40.0, hook=hook)
    assert modes_of(mm)[:4] == [SETUP, PULL, RAISE, TRACK]
    assert max(np.linalg.norm(p - loads[0]) for p in loads) < 0.01
    away = math.hypot(*load_xy)
    first = mm.transitions[0].reason
    assert "above the measured load" in first and f"{away:.2f} m away" in first
    # the lift starts over the load: the Raise reference begins at the load's measured position
    raise_ref = next(st.reference for st in steps if st.mode == RAISE)
    assert math.hypot(raise_ref.pos_enu_m[0] - load_xy[0], raise_ref.pos_enu_m[1] - load_xy[1]) < 0.01


def test_an_aborted_run_reports_the_cause_not_the_landing():
    mm, _, _ = machine()
    w = World()

    def hook(world, m):
        if m.mode == TRACK and world.cable_cut_at is None:
            world.cable_cut_at = world.t + 1.0

    steps = run(mm, w, 60.0, hook=hook)
    assert steps[-1].done and steps[-1].aborted
    assert modes_of(mm)[-1] == DONE and "landed" in mm.transitions[-1].reason
    assert steps[-1].reason.startswith("abort: tension lost in Track"), steps[-1].reason


def test_track_error_over_the_mission_limit_is_not_completed():
    text = PAPER + "limits: {track_error_max_m: 0.05}\n"
    mm, _, _ = machine(text)
    steps = run(mm, World(tau_s=0.2), 60.0)  # the slow world lags the Track reference by > 5 cm
    assert steps[-1].done and steps[-1].aborted
    assert HOVER in modes_of(mm) and HOLD not in modes_of(mm)
    why = steps[-1].reason
    assert why.startswith("abort: Track error") and "limits.track_error_max_m" in why
    # the default limit (0.25 m) lets the same lag through
    mm2, _, _ = machine()
    assert not run(mm2, World(tau_s=0.2), 60.0)[-1].aborted


class RefRecorder(FixedThrust):
    def __init__(self, name: str, thrust_n: float) -> None:
        super().__init__(name, thrust_n)
        self.refs: list[tuple[str, Reference]] = []

    def update(self, state: CargoState, ref: Reference) -> Command:
        self.refs.append((state.t_s, ref))
        return super().update(state, ref)


def test_set_down_feeds_the_hanging_load_weight_forward_until_the_cable_slackens():
    m = mission_from_text(DELIVERY)
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    pose = RefRecorder("pose", 0.7 * 9.81)
    cs = ControllerSet("trivial", pose, FixedThrust("load", 0.75 * 9.81))
    mm = ModeMachine(m, cs, m.params)
    steps = {round(st.t_s, 6): st for st in run(mm, World(), 80.0)}
    assert SETDOWN in modes_of(mm)
    p = m.params
    weight_acc = p.m_l_kg * p.g_m_s2 / p.m_v_kg

    def added(mode: str) -> list[float]:
        """What the machine added to the mode's reference acceleration (z) for the pose law."""
        return [r.acc_enu_m_s2[2] - steps[round(t, 6)].reference.acc_enu_m_s2[2]
                for t, r in pose.refs if steps[round(t, 6)].mode == mode]

    set_down = added(SETDOWN)
    # the first SetDown step: the load hangs, its weight is fed forward
    assert set_down[0] == pytest.approx(weight_acc, abs=1e-6)
    # once the load is down and the cable slack: nothing added
    assert set_down[-1] == 0.0
    # Setup (the load on the ground, the cable straight at the end) never gets it
    assert added(SETUP) and all(a == 0.0 for a in added(SETUP))


def test_a_load_thrown_up_is_not_pushed_through_the_cable():
    from companion.flight.limits import tilt_deg
    from companion.flight.step import build_machine

    m = mission_from_text(PAPER)
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    mm = build_machine(m)  # the mission's real controllers (DQ, estimation on)
    w = World()
    while mm.mode != TRACK and w.t < 40.0:
        st = mm.step(w.state())
        w.advance(st.reference)
    assert mm.mode == TRACK
    ref = st.reference
    # the load 0.2 m above its reference and flying up at 3 m/s: the law would ask for a
    # downward cable (its load acceleration below −g), which a cable cannot give
    load = (ref.pos_enu_m[0], ref.pos_enu_m[1], ref.pos_enu_m[2] + 0.2)
    uav = (load[0], load[1], load[2] + 0.25)
    s = CargoState(w.t, uav, (0.0, 0.0, 3.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), load, (0.0, 0.0, 3.0))
    raw = mm.controllers.load.update(s, mm.step(s).reference)
    assert raw.debug["qcd_z"] <= 0.0  # what the load law alone would command
    cmd = mm.step(dataclasses.replace(s, t_s=s.t_s + DT)).command
    assert cmd.debug.get("slack_recovery") == 1.0 and mm.slack_recoveries >= 1
    assert tilt_deg(cmd.quat_wxyz) < 30.0 and cmd.thrust_n >= 0.0


def test_the_preview_sees_the_planned_reference_including_the_next_phase():
    from companion.flight.step import build_machine

    m = mission_from_text(PAPER.replace("name: t\n", "name: t\ncontroller: {preview: {horizon_s: 0.4}}\n"))
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    mm = build_machine(m)
    w = World()
    seen: list[tuple[str, float, Reference, float]] = []
    raise_end: dict[str, object] = {}
    while not mm.done and w.t < 40.0:
        st = mm.step(w.state())
        if st.mode == RAISE and "plan" not in raise_end:
            # entering Raise, its end (and so Track's start) is fixed: the plan already holds Track
            t_end = mm.transitions[-1].t_s + 3.0
            raise_end["plan"] = [mm.planned_reference(t_end + dt) for dt in (0.1, 0.5, 1.0)]
            raise_end["t"] = t_end
        seen.append((st.mode, st.t_s, st.reference, st.command.debug.get("preview_on", -1.0)))
        w.advance(st.reference)
    assert modes_of(mm) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE]
    t_end = float(raise_end["t"])  # type: ignore[arg-type]
    planned = raise_end["plan"]
    assert isinstance(planned, list)
    flown = {round(t, 6): r for mode, t, r, _ in seen if mode == TRACK}
    for dt, p in zip((0.1, 0.5, 1.0), planned, strict=True):
        r = flown[round(t_end + dt, 6)]
        assert math.dist(p.pos_enu_m, r.pos_enu_m) < 1e-9 and math.dist(p.acc_enu_m_s2, r.acc_enu_m_s2) < 1e-9
    # the preview was on through Raise, Track and Hold (away from the slack/taut hand-overs)
    on = [p for mode, t, _, p in seen if mode in (RAISE, TRACK, HOLD)]
    assert sum(1 for p in on if p == 1.0) >= 0.95 * len(on)


def test_the_planned_window_is_the_planned_reference_and_the_preview_flies_the_same_with_it():
    """ModeMachine.planned_window's rows are planned_reference's samples bit for bit, across the
    phases' hand-overs (Raise → Track → Hold), and a preview fed sample by sample (no window)
    commands the very same bits over the whole flight."""
    import numpy as np

    from companion.control.factory import set_preview_source
    from companion.flight.step import build_machine

    m = mission_from_text(PAPER.replace("name: t\n", "name: t\ncontroller: {preview: {horizon_s: 0.4}}\n"))
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    windowed, sampled = build_machine(m), build_machine(m)
    assert set_preview_source(sampled.controllers, sampled.planned_reference)  # the same, no window
    offs = np.array([-0.2 + (k + 0.5) * 0.4 / 24 for k in range(24)])
    w = World()
    checked = crossed = 0
    while not windowed.done and w.t < 40.0:
        s = w.state()
        a, b = windowed.step(s), sampled.step(s)
        assert a.mode == b.mode and a.command.quat_wxyz == b.command.quat_wxyz
        assert a.command.thrust_n == b.command.thrust_n
        assert a.command.debug == b.command.debug
        if a.mode in (RAISE, TRACK, HOLD):
            rows = windowed.planned_window(s.t_s, offs, a.reference.target)
            samples = [windowed.planned_reference(s.t_s + float(o)) for o in offs]
            if rows is None:
                assert any(r.target != a.reference.target for r in samples)
            else:
                want = np.array([(*r.pos_enu_m, *r.vel_enu_m_s, *r.acc_enu_m_s2) for r in samples])
                assert rows.tobytes() == want.tobytes()
                checked += 1
                # a window over a phase's end: its samples come from two planned segments
                starts = [seg[0] for seg in windowed._plan[1:]]
                crossed += any(s.t_s + offs[0] < t0 <= s.t_s + offs[-1] for t0 in starts)
        w.advance(a.reference)
    assert modes_of(windowed) == [SETUP, PULL, RAISE, TRACK, HOLD, DONE]
    assert checked > 500 and crossed >= 20


@pytest.mark.parametrize("starts", [(0.0, 2.0, 7.0), (0.0, 3.0, 3.0), (5.0, 2.0, 7.0), (1.0,)])
def test_the_window_s_segments_are_chosen_as_planned_reference_chooses(starts) -> None:
    """Each sample of a window lies in the last segment starting at or before it, else the first
    (planned_reference's rule), also for starts out of time order."""
    import numpy as np

    from companion.flight.mode_plan import _runs
    from companion.flight.trajectories import Hold

    plan = [(t0, Hold((float(m), 0.0, 0.0))) for m, t0 in enumerate(starts)]
    offs = np.array([-4.0 + 0.25 * k for k in range(40)])
    t = 4.5
    got = [None] * len(offs)
    for t0, traj, i, j in _runs(plan, t, offs):
        for k in range(i, j):
            assert got[k] is None
            got[k] = (t0, traj)
    for k, o in enumerate(offs):
        want = plan[0]
        for seg in plan[1:]:
            if seg[0] <= t + float(o):
                want = seg
        assert got[k] == want, k


def test_the_shared_estimate_survives_every_hand_over_and_a_new_flight_starts_from_zero():
    """reset() semantics: a controller's reset() (at each slack/taut hand-over) restarts its
    integration clock only; the thrust-scale / force estimate is the vehicle's, carried from
    Setup through Pull, Raise, ... A new machine (a new flight) starts from zero."""
    from companion.flight.step import build_machine

    m = mission_from_text(PAPER)
    m = dataclasses.replace(m, limits=dataclasses.replace(m.limits, speed_max_m_s=100.0))
    mm = build_machine(m)
    w = World(tau_s=0.3)  # a lagging UAV: the Setup error feeds the thrust-scale estimate
    sigma: list[tuple[str, float]] = []
    while mm.mode not in (RAISE,) and w.t < 30.0:
        st = mm.step(w.state())
        sigma.append((st.mode, st.command.debug["est_thrust_frac"]))
        w.advance(st.reference)
    last_setup = [x for mode, x in sigma if mode == SETUP][-1]
    first_pull = next(x for mode, x in sigma if mode == PULL)
    assert abs(last_setup) > 1e-3  # something was learnt during Setup
    assert abs(first_pull - last_setup) < 0.01 * abs(last_setup) + 1e-4  # carried, not reset
    fresh = build_machine(m).step(World().state())
    assert fresh.command.debug["est_thrust_frac"] == 0.0
