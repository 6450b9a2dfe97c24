"""Geometric baseline (Sreenath 2013 / Lee 2010) in the project's convention.

Closed loops run on a small integrator written here from Newton's laws (taut cable: point-mass
load, massless rod of length l, rigid-body UAV driven by thrust along body z and body torque),
independent of companion.model.cargo and of the controller's own equations:
  m (T̈_l + g e3) = (p·F + m_v l |ṗ|²) p,   m_v l (p̈ + |ṗ|² p) = (I − ppᵀ) F,   p = (T_v − T_l)/l,
  q̇ = ½ q ⊗ Ω,  J Ω̇ = M − Ω × JΩ,  F = f R e3.
The derivation: the tension t p acts up on the load and down on the UAV; eliminating t with the
constraint |T_v − T_l| = l (so p·p̈ = −|ṗ|²) gives the two lines above (NOTES.md point 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.algebra.quaternion import Quaternion
from companion.control.base import Controller
from companion.control.gains import default_gains
from companion.control.geometric import (
    GeometricLoadController,
    GeometricPoseController,
    lee_attitude,
    unit_vector_derivatives,
)
from companion.flight.trajectories import Hold, make_trajectory
from companion.model.state import CargoParams, CargoState, Reference
from companion.offline.measure import cargo_state_from_plant

P = CargoParams()
GAINS = default_gains("geometric", P)
DT = 0.002  # RK4 step (the fastest loop, attitude, is 25 rad/s)
CTRL_EVERY = 5  # control at 100 Hz, zero-order hold


def qmul(a, b):
    return np.array(Quaternion(*a) * Quaternion(*b))


def rot(q, v):
    return np.array(Quaternion(*q).rotate(v))


class Taut:
    """RK4 integrator of the taut cable system; state x_L, v_L, p, ṗ, q, Ω."""

    def __init__(
        self, load_pos, p, q=(1.0, 0.0, 0.0, 0.0), load_vel=(0, 0, 0), pdot=(0, 0, 0), omega=(0, 0, 0)
    ):
        self.t = 0.0
        self.x = [
            np.array(load_pos, float),
            np.array(load_vel, float),
            np.array(p, float) / np.linalg.norm(p),
            np.array(pdot, float),
            np.array(q, float),
            np.array(omega, float),
        ]
        self.min_tension = math.inf

    def deriv(self, x, f, M):
        _xl, vl, p, pd, q, w = x
        m, mv, l, g = P.m_total_kg, P.m_v_kg, P.cable_length_m, P.g_m_s2
        J = np.array(P.inertia_diag_kg_m2)
        F = f * rot(q, (0.0, 0.0, 1.0))
        along = p @ F + mv * l * (pd @ pd)
        acc_l = along / m * p - np.array([0, 0, g])
        pdd = (F - (p @ F) * p) / (mv * l) - (pd @ pd) * p
        qd = 0.5 * qmul(q, (0.0, *w))
        wd = (np.array(M) - np.cross(w, J * w)) / J
        return [vl, acc_l, pd, pdd, qd, wd], (P.m_l_kg / m) * along

    def step(self, f, M, n):
        for _ in range(n):
            k1, t1 = self.deriv(self.x, f, M)
            k2, _ = self.deriv([a + 0.5 * DT * b for a, b in zip(self.x, k1)], f, M)
            k3, _ = self.deriv([a + 0.5 * DT * b for a, b in zip(self.x, k2)], f, M)
            k4, _ = self.deriv([a + DT * b for a, b in zip(self.x, k3)], f, M)
            self.x = [a + DT / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(self.x, k1, k2, k3, k4)]
            p = self.x[2] / np.linalg.norm(self.x[2])
            self.x[2] = p
            self.x[3] = self.x[3] - (self.x[3] @ p) * p
            self.x[4] = self.x[4] / np.linalg.norm(self.x[4])
            self.min_tension = min(self.min_tension, t1)
            self.t += DT

    def state(self) -> CargoState:
        xl, vl, p, pd, q, w = self.x
        l = P.cable_length_m
        return CargoState(
            self.t, tuple(xl + l * p), tuple(vl + l * pd), tuple(q), tuple(w), tuple(xl), tuple(vl)
        )


def swing_deg(s: CargoState) -> float:
    d = np.subtract(s.uav_pos_enu_m, s.load_pos_enu_m)
    return math.degrees(math.acos(d[2] / np.linalg.norm(d)))


def fly(ctl, world: Taut, traj, t_end: float):
    log = []
    while world.t < t_end - 1e-9:
        s = world.state()
        ref = traj.sample(s.t_s)
        cmd = ctl.update(s, ref)
        log.append((s, ref, cmd))
        world.step(cmd.thrust_n, cmd.torque_flu_nm, CTRL_EVERY)
    return log


def test_contract():
    for c in (GeometricLoadController(P, GAINS), GeometricPoseController(P, GAINS)):
        assert isinstance(c, Controller)
        c.reset()
    # a mapping with scalars works as well as the gains dataclass
    GeometricLoadController(
        P, {k: 1.0 for k in ("k_x", "k_v", "k_q", "k_w", "k_R", "k_Omega", "k_x_uav", "k_v_uav")}
    )
    with pytest.raises(ValueError):
        GeometricLoadController(P, GAINS, cable_ff="filtered")


def test_unit_vector_derivatives_match_finite_differences():
    def v(t):
        return np.array([math.sin(t), 0.3 * math.cos(2 * t), 9.81 + 0.5 * t * t])

    def dv(t):
        return np.array([math.cos(t), -0.6 * math.sin(2 * t), t])

    def d2v(t):
        return np.array([-math.sin(t), -1.2 * math.cos(2 * t), 1.0])

    def d3v(t):
        return np.array([-math.cos(t), 2.4 * math.sin(2 * t), 0.0])

    def u(t):
        return unit_vector_derivatives(tuple(v(t)), tuple(dv(t)), tuple(d2v(t)), tuple(d3v(t)))

    h = 1e-5
    for t in (0.1, 0.7, 1.9):
        lo, hi, mid = u(t - h), u(t + h), u(t)
        for k in range(3):
            np.testing.assert_allclose((np.array(hi[k]) - np.array(lo[k])) / (2 * h), mid[k + 1], atol=1e-6)
        assert np.linalg.norm(mid[0]) == pytest.approx(1.0)


def test_hover_attitude_output():
    """At rest in hover: level attitude with the reference yaw, thrust = total weight, zero torque."""
    ctl = GeometricLoadController(P, GAINS)
    yaw = 0.7
    s = CargoState(
        0.0,
        (0, 0, 1.3),
        (0, 0, 0),
        tuple(Quaternion.from_axis_angle((0, 0, 1), yaw)),
        (0, 0, 0),
        (0, 0, 1.0),
        (0, 0, 0),
    )
    cmd = ctl.update(s, Reference(0.0, (0, 0, 1.0), yaw_rad=yaw))
    assert cmd.thrust_n == pytest.approx(P.m_total_kg * P.g_m_s2)
    np.testing.assert_allclose(cmd.quat_wxyz, tuple(Quaternion.from_axis_angle((0, 0, 1), yaw)), atol=1e-12)
    np.testing.assert_allclose(cmd.torque_flu_nm, 0.0, atol=1e-12)
    # load displaced +x: the cable is commanded to tilt −x, so the thrust tilts −x (UAV leads)
    s2 = CargoState(0.0, (0.1, 0, 1.3), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0.1, 0, 1.0), (0, 0, 0))
    cmd2 = ctl.update(s2, Reference(0.0, (0, 0, 1.0)))
    assert cmd2.debug["p_c_x"] < 0 and rot(cmd2.quat_wxyz, (0, 0, 1))[0] < 0


def test_attitude_rate_feedforward_matches_rotation_rate():
    """Ω_c returned by the attitude extraction is the body rate of R_c(t) (finite differences)."""

    def force(t):
        return (0.8 * math.sin(t), 0.5 * math.cos(1.3 * t), 7.0 + 0.3 * t)

    def dforce(t):
        return (0.8 * math.cos(t), -0.65 * math.sin(1.3 * t), 0.3)

    s = CargoState(0.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0.7), (0, 0, 0))
    J, k = P.inertia_diag_kg_m2, (1.0, 1.0, 1.0)
    h = 1e-6
    for t in (0.3, 1.1):

        def qc(tt):
            r = Reference(tt, (0, 0, 0), yaw_rad=0.4 + 0.2 * tt, yaw_rate_rad_s=0.2)
            return lee_attitude(force(tt), dforce(tt), r, s, J, k, k)

        q0, _, om, _, _ = qc(t)
        q1 = qc(t + h)[0]
        dq = Quaternion(*q0).conj() * Quaternion(*q1)
        om_fd = np.array(dq.canonical().vec) * 2.0 / h
        np.testing.assert_allclose(om_fd, om, atol=1e-4)


def perturbed_hover(gains, cable_ff: str, t_end: float):
    """10° swing, 5 cm load offset, 0.2 rad attitude error, body rates 0.5 rad/s."""
    sw = math.radians(10.0)
    world = Taut(
        load_pos=(0.05, -0.03, 1.0),
        p=(math.sin(sw), 0.0, math.cos(sw)),
        q=tuple(Quaternion.from_axis_angle((1, 1, 0), 0.2)),
        omega=(0.5, -0.3, 0.2),
    )
    ctl = GeometricLoadController(P, gains, cable_ff)
    return world, fly(ctl, world, Hold((0.0, 0.0, 1.0), 10.0), t_end)


def test_hover_with_load_from_perturbed_state():
    """Project gains (matched to the DQ defaults): swing < 1° from 4 s on (measured 3.1 s), load
    error < 2 mm from 6 s on, cable taut throughout."""
    world, log = perturbed_hover(GAINS, "closed_loop", 8.0)
    assert max(swing_deg(s) for s, _, _ in log if s.t_s >= 4.0) < 1.0
    assert (
        max(np.linalg.norm(np.subtract(s.load_pos_enu_m, r.pos_enu_m)) for s, r, _ in log if s.t_s >= 6.0)
        < 2e-3
    )
    assert world.min_tension > 0.0


def test_flat_cable_feedforward_needs_time_scale_separation():
    """The authors' MATLAB feeds forward the flat reference's q̇_d, q̈_d only. Linearised in hover
    that loop is s⁴ + 2ζ_cω_c s³ + ω_c² s² + ω_c² 2ζω s + ω_c² ω² (cable ω_c, ζ_c; load ω, ζ = 1):
    with cable 3 rad/s / ζ 0.6 over position 2 rad/s (the project's earlier, 1.5× separated
    defaults) the s² Routh entry is negative (unstable); with the project's 3× separated defaults
    (cable 5 rad/s / ζ 0.7 over 1.7 rad/s) and with NOTES.md's 10 rad/s over 3 rad/s it is stable.
    All three seen here."""
    from companion.control.gains import GainRule, design_dq_gains, match_geometric_gains

    close = match_geometric_gains(design_dq_gains(GainRule(pos_wn=2.0, cable_wn=3.0, cable_zeta=0.6)), P)
    _, log = perturbed_hover(close, "flat", 8.0)
    assert max(swing_deg(s) for s, _, _ in log if s.t_s >= 6.0) > 5.0  # diverging
    stiff = match_geometric_gains(design_dq_gains(GainRule(pos_wn=3.0, cable_wn=10.0, cable_zeta=1.0)), P)
    for gains, t_end in ((GAINS, 8.0), (stiff, 6.0)):  # defaults settle slower: measured 0.62° after 6 s
        world, log = perturbed_hover(gains, "flat", t_end)
        assert max(swing_deg(s) for s, _, _ in log if s.t_s >= t_end - 2.0) < 1.0
        assert world.min_tension > 0.0


def test_tracks_circle():
    """1 m circle, 8 s period (0.79 m/s): load error below 1.5 cm all the way (measured 7.3 mm),
    6 mm RMS (measured 3.0 mm)."""
    world = Taut(load_pos=(0.0, 0.0, 1.0), p=(0.0, 0.0, 1.0))
    traj = make_trajectory(
        "circle", {"radius_m": 1.0, "period_s": 8.0, "turns": 1, "ramp_s": 2.0}, (0, 0, 1.0)
    )
    ctl = GeometricLoadController(P, GAINS)
    log = fly(ctl, world, traj, traj.duration_s + 1.0)
    errs = np.array([np.linalg.norm(np.subtract(s.load_pos_enu_m, r.pos_enu_m)) for s, r, _ in log])
    assert errs.max() < 0.015
    assert math.sqrt(float(np.mean(errs**2))) < 0.006
    assert world.min_tension > 0.0


def test_pose_controller_hover_and_step():
    """UAV alone (cable slack): Lee's SE(3) law converges from a 0.3 rad tilt and a 10 cm offset."""
    J = np.array(P.inertia_diag_kg_m2)
    ctl = GeometricPoseController(P, GAINS)
    pos, vel = np.array([0.1, 0.0, 1.0]), np.zeros(3)
    q, w = np.array(Quaternion.from_axis_angle((1, 1, 0), 0.3)), np.zeros(3)
    ref = Reference(0.0, (0.0, 0.05, 1.05), target="uav")
    dt = 0.001
    for k in range(6000):
        if k % CTRL_EVERY == 0:
            cmd = ctl.update(
                CargoState(k * dt, tuple(pos), tuple(vel), tuple(q), tuple(w), (0, 0, 0), (0, 0, 0)), ref
            )
        F = cmd.thrust_n * rot(q, (0, 0, 1))
        vel = vel + dt * (F / P.m_v_kg - np.array([0, 0, P.g_m_s2]))
        pos = pos + dt * vel
        w = w + dt * (np.array(cmd.torque_flu_nm) - np.cross(w, J * w)) / J
        q = np.array((Quaternion(*q) * Quaternion.from_rotation_vector(tuple(w * dt))).normalized())
    np.testing.assert_allclose(pos, ref.pos_enu_m, atol=2e-3)
    assert np.linalg.norm(w) < 1e-3


class OnPlant:
    """The same closed loops on the project's simulator (sitl_sim.plant.physics.Plant.step_wrench:
    rigid body, unilateral cable with slack/taut events, ground), derived independently."""

    def __init__(self, load_pos, p, q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)):
        from sitl_sim.plant.params import load_vehicle
        from sitl_sim.plant.physics import Plant

        vehicle = load_vehicle(
            Path(__file__).resolve().parent.parent / "config" / "vehicles" / "paper_table1.yaml"
        )
        self.plant = Plant(vehicle, dt_s=0.001)
        l = P.cable_length_m
        uav = tuple(np.add(load_pos, np.multiply(l, p)))
        self.plant.set_state(
            uav_pos_enu_m=uav, load_pos_enu_m=load_pos, uav_quat_wxyz=q, uav_omega_flu_rad_s=omega
        )
        self.always_taut = True

    @property
    def t(self) -> float:
        return self.plant.t_s

    def step(self, f, M, n):
        for _ in range(n * round(DT / 0.001)):  # n integrator steps of DT = n·DT/1 ms plant steps
            self.plant.step_wrench(f, M, 1)
            self.always_taut &= self.plant.state.cable_taut

    def state(self) -> CargoState:
        return cargo_state_from_plant(self.plant.state)


def test_on_plant_hover_and_circle():
    sw = math.radians(10.0)
    world = OnPlant(
        (0.05, -0.03, 1.0),
        (math.sin(sw), 0.0, math.cos(sw)),
        tuple(Quaternion.from_axis_angle((1, 1, 0), 0.2)),
        (0.5, -0.3, 0.2),
    )
    log = fly(GeometricLoadController(P, GAINS), world, Hold((0.0, 0.0, 1.0), 10.0), 6.0)
    assert max(swing_deg(s) for s, _, _ in log if s.t_s >= 4.0) < 1.0
    assert world.always_taut
    world = OnPlant((0.0, 0.0, 1.0), (0.0, 0.0, 1.0))
    traj = make_trajectory(
        "circle", {"radius_m": 1.0, "period_s": 8.0, "turns": 1, "ramp_s": 2.0}, (0, 0, 1.0)
    )
    log = fly(GeometricLoadController(P, GAINS), world, traj, traj.duration_s + 1.0)
    errs = np.array([np.linalg.norm(np.subtract(s.load_pos_enu_m, r.pos_enu_m)) for s, r, _ in log])
    assert errs.max() < 0.015 and world.always_taut
