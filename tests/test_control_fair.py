"""The fair geometric baseline equals the DQ law where the theory says so; integral action and
preview behave as designed (companion.control.{geometric,estimation,preview})."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.algebra.quaternion import Quaternion
from companion.control.estimation import BiasEstimate, EstimationOptions, IntegralController
from companion.control.factory import GainsError, make_controller_set, parse_options, set_preview_source
from companion.control.geometric import GeometricLoadController
from companion.control.preview import PreviewController, kernel_weights
from companion.model.state import CargoParams, CargoState, Command, Reference

P = CargoParams()


def _state(rng: np.random.Generator, tilt: float, rate: float) -> CargoState:
    ax = rng.normal(size=3)
    ax[2] = 0.0
    ax /= np.linalg.norm(ax)
    th = rng.uniform(0.0, tilt)
    p = np.array([math.sin(th) * ax[0], math.sin(th) * ax[1], math.cos(th)])
    xl = rng.normal(scale=0.05, size=3)
    vl = rng.normal(scale=0.2, size=3)
    pdot = np.cross(rng.normal(scale=rate, size=3), p)
    q = rng.normal(size=4)
    q[0] += 8.0
    q /= np.linalg.norm(q)
    return CargoState(0.0, tuple(xl + P.cable_length_m * p), tuple(vl + P.cable_length_m * pdot), tuple(q),
                      tuple(rng.normal(scale=0.3, size=3)), tuple(xl), tuple(vl))


def _ref(rng: np.random.Generator) -> Reference:
    def v(s: float) -> tuple[float, float, float]:
        return tuple(rng.normal(scale=s, size=3))  # type: ignore[return-value]

    return Reference(0.0, v(0.05), v(0.3), v(0.5), v(1.0), v(2.0), float(rng.uniform(-3, 3)), 0.0, "load")


def _force(c: Command) -> np.ndarray:
    return np.array([c.debug["force_x_n"], c.debug["force_y_n"], c.debug["force_z_n"]])


def _b3_and_rate(c: Command) -> tuple[np.ndarray, np.ndarray]:
    """Commanded thrust axis and its rate ḃ3 = R_c (Ω_c × e3): independent of how yaw is extracted."""
    R = np.array(Quaternion(*c.quat_wxyz).to_rotation_matrix())
    w = np.array(c.body_rate_ff_flu_rad_s)
    return R[:, 2], R @ np.cross(w, [0.0, 0.0, 1.0])


def test_fair_geometric_equals_dq_when_the_cable_is_at_rest() -> None:
    """With ṗ = 0 (any tilt, attitude, yaw, error and reference) the two taut-cable laws are the
    same closed form: the along-cable force, the across-cable PD + feed-forward, the desired
    direction (Sreenath's centripetal term m_v l |ṗ|² p vanishes) and Ḟ = Ȧ. Tolerance 1e-9 N on
    ≈ 7 N: both are a few dozen float operations on the same numbers (rounding ~1e-14)."""
    rng = np.random.default_rng(10)
    dq = make_controller_set("dq", P).load
    geo = make_controller_set("geometric", P).load
    for _ in range(300):
        s, r = _state(rng, 0.8, 0.0), _ref(rng)
        a, b = dq.update(s, r), geo.update(s, r)
        assert np.allclose(_force(a), _force(b), rtol=0.0, atol=1e-9)
        assert a.thrust_n == pytest.approx(b.thrust_n, abs=1e-9)
        (ba, ra), (bb, rb) = _b3_and_rate(a), _b3_and_rate(b)
        assert np.allclose(ba, bb, atol=1e-9) and np.allclose(ra, rb, atol=1e-7)


def test_fair_geometric_differs_from_dq_by_the_centripetal_direction_term() -> None:
    """With ṗ ≠ 0 the laws differ (the geometric desired direction includes −m_v l |ṗ|² p): a
    difference that exists, grows with |ṗ|, and is second order in |ṗ|."""
    dq = make_controller_set("dq", P).load
    geo = make_controller_set("geometric", P).load
    diffs = []
    for rate in (0.05, 0.1, 0.2):
        rng = np.random.default_rng(3)  # the same states and references, only ṗ scaled
        d = 0.0
        for _ in range(100):
            s, r = _state(rng, 0.3, rate), _ref(rng)
            d += float(np.linalg.norm(_force(dq.update(s, r)) - _force(geo.update(s, r))))
        diffs.append(d)
    assert diffs[0] > 0.0
    assert 3.0 < diffs[1] / diffs[0] < 5.0 and 3.0 < diffs[2] / diffs[1] < 5.0


def test_nominal_feedforward_is_the_earlier_baseline() -> None:
    """'nominal' takes the body-rate feed-forward from the reference only: with a position error
    and the same reference, its rates ignore the error; 'commanded' includes it."""
    cs = parse_options({"options": {"feedforward": "nominal"}})
    assert cs.feedforward == "nominal"
    from companion.control.gains import default_gains

    g = default_gains("geometric", P)
    nom, com = GeometricLoadController(P, g, feedforward="nominal"), GeometricLoadController(P, g)
    rest = CargoState(0.0, (0.0, 0.0, 0.3), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                      (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    moving = CargoState(0.0, (0.0, 0.0, 0.3), (0.2, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                        (0.0, 0.0, 0.0), (0.2, 0.0, 0.0))
    ref = Reference(0.0, (0.0, 0.0, 0.0))
    w_nom = nom.update(moving, ref).body_rate_ff_flu_rad_s
    assert w_nom == pytest.approx(nom.update(rest, ref).body_rate_ff_flu_rad_s)
    assert abs(com.update(moving, ref).body_rate_ff_flu_rad_s[1]) > 0.03


@pytest.mark.parametrize("kind", ["dq", "geometric"])
def test_uav_force_feedforward_adds_to_the_commanded_force(kind: str) -> None:
    rng = np.random.default_rng(5)
    ctl = make_controller_set(kind, P).load
    s, r = _state(rng, 0.3, 0.5), _ref(rng)
    f0 = _force(ctl.update(s, r))
    ctl.set_uav_force_ff((0.2, -0.1, 0.0))  # type: ignore[attr-defined]
    assert np.allclose(_force(ctl.update(s, r)) - f0, [0.2, -0.1, 0.0], atol=1e-12)


def test_options_are_validated() -> None:
    with pytest.raises(GainsError, match=r"options\.feedforward"):
        parse_options({"options": {"feedforward": "bogus"}})
    with pytest.raises(GainsError, match=r"options\.estimation"):
        parse_options({"options": {"estimation": {"ki_ratio": 2.0}}})
    with pytest.raises(GainsError, match=r"options\.preview"):
        parse_options({"options": {"preview": {"horizon_s": -1}}})
    with pytest.raises(GainsError, match=r"options\.wind"):
        parse_options({"options": {"wind": 1}})
    cs = make_controller_set("dq", P, {"options": {"estimation": True, "preview": True}})
    assert isinstance(cs.load, IntegralController) and isinstance(cs.load.inner, PreviewController)
    assert cs.pose.estimate is cs.load.estimate  # type: ignore[attr-defined]
    assert set_preview_source(cs, lambda t: Reference(t, (0.0, 0.0, 0.0)))
    assert not set_preview_source(make_controller_set("dq", P), None)


class _Recorder:
    name = "rec"

    def __init__(self) -> None:
        self.refs: list[Reference] = []

    def reset(self) -> None:
        return None

    def update(self, state: CargoState, ref: Reference) -> Command:
        self.refs.append(ref)
        return Command((1.0, 0.0, 0.0, 0.0), 7.0)


def _hover_state(t: float, z_load: float, x_load: float = 0.0) -> CargoState:
    return CargoState(t, (x_load, 0.0, z_load + 0.3), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                      (x_load, 0.0, z_load), (0.0, 0.0, 0.0))


def test_integral_action_sign_rate_limit_and_clamp() -> None:
    """Below the reference the thrust grows, beside it the feed-forward pushes back; the rate is
    bounded by the clipped error and the state by its clamp (anti-windup)."""
    rec = _Recorder()
    opts = EstimationOptions(ki_ratio=0.5, error_clip_m=0.05, max_thrust_frac=0.2, max_horizontal_m_s2=0.5,
                             observer_rad_s=0.0)
    est = BiasEstimate()
    ctl = IntegralController(rec, (4.0, 4.0, 4.0), (4.0, 4.0, 4.0), 0.75, 9.81, est, opts)
    ref = Reference(0.0, (0.0, 0.0, 1.0))
    cmds = [ctl.update(_hover_state(0.01 * k, 0.0, 1.0), ref) for k in range(3)]  # 1 m low, 1 m east
    ki = 0.5 * 16.0
    assert est.sigma == pytest.approx(2 * 0.01 * ki * 0.05 / 9.81)  # clipped error, not 1 m
    assert cmds[2].thrust_n == pytest.approx(7.0 * (1.0 + est.sigma))
    assert rec.refs[2].acc_enu_m_s2[0] < 0.0
    for k in range(3, 3000):
        ctl.update(_hover_state(0.01 * k, 0.0, 1.0), ref)
    assert est.sigma == pytest.approx(0.2) and est.force_xy_n[0] == pytest.approx(-0.5 * 0.75)
    ctl.reset()
    assert est.sigma == pytest.approx(0.2)  # carried over the pose ↔ load hand-over
    est.reset()
    assert est.sigma == 0.0


def test_momentum_observer_finds_a_constant_force() -> None:
    """A UAV (0.7 kg, level thrust: no horizontal force commanded) accelerating at d/m from an
    unknown 0.3 N: the estimate converges to d with the observer's time constant 1/L."""
    rec = _Recorder()
    est = BiasEstimate()
    ctl = IntegralController(rec, (4.0, 4.0, 4.0), (4.0, 4.0, 4.0), 0.7, 9.81, est,
                             EstimationOptions(observer_rad_s=2.0))
    ref = Reference(0.0, (0.0, 0.0, 1.0), target="uav")
    d, m, dt = 0.3, 0.7, 0.01
    for k in range(301):
        t = k * dt
        v = d / m * t
        st = CargoState(t, (0.0, 0.0, 1.0), (v, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        ctl.update(st, ref)
        if k == 50:  # one time constant (0.5 s): 1 − 1/e of the way
            assert -est.force_xy_n[0] == pytest.approx(d * (1 - math.exp(-1.0)), rel=0.05)
    assert -est.force_xy_n[0] == pytest.approx(d, rel=0.01)  # 6 time constants
    assert rec.refs[-1].acc_enu_m_s2[0] == pytest.approx(est.force_xy_n[0] / m)  # slack: cancelled at the UAV


def _sim1(**kw):  # type: ignore[no-untyped-def]
    import dataclasses
    from pathlib import Path

    from companion.mission.load import load_mission

    m = load_mission(Path(__file__).resolve().parents[1] / "config" / "missions" / "paper_sim1.yaml")
    if kw.pop("long_hold", False):
        m = dataclasses.replace(m, phases=dataclasses.replace(
            m.phases, hold=dataclasses.replace(m.phases.hold, duration_s=5.0)))
    return m


def _with_est(m, kind: str, est: object):  # type: ignore[no-untyped-def]
    import dataclasses

    ctl = m.controller
    gains = dict(ctl.gains_for(kind))
    gains["options"] = {"estimation": est}
    field = "dq_gains" if kind == "dq" else "geometric_gains"
    return dataclasses.replace(m, controller=dataclasses.replace(ctl, **{field: gains}))


@pytest.mark.parametrize("scale", [0.65, 1.35])
def test_estimation_completes_with_the_hover_thrust_35_percent_off(scale: float) -> None:
    """The plant's thrust ×scale against the companion's nominal curve (a wrong MPC_THR_HOVER):
    without estimation Setup times out (measured 20.6 s / 17.5 s); with it the mission completes and
    the Track error stays within 1.2× the nominal run's (measured 1.01–1.02×)."""
    import dataclasses

    from companion.offline.simulate import simulate

    m = _sim1()
    nominal = simulate(m, controller="dq", plots=False, stop_after_mode="Track").summary["track"]
    plant = dataclasses.replace(m.vehicle, max_thrust_per_rotor_n=m.vehicle.max_thrust_per_rotor_n * scale)
    res = simulate(_with_est(m, "dq", True), controller="dq", plant_params=plant, plots=False,
                   stop_after_mode="Track")
    assert res.completed
    for k in ("load_pos_err_max_m", "load_pos_err_rms_m"):
        assert res.summary["track"][k] <= 1.2 * nominal[k]


@pytest.mark.parametrize("kind", ["dq", "geometric"])
def test_estimation_holds_the_load_against_wind_and_a_heavier_load(kind: str) -> None:
    """0.3 N constant wind on the UAV and a load 30 % heavier than the mission says: without
    estimation Setup times out; with it the load error 3 s into Hold is below 5 mm (measured 3.3)."""
    import dataclasses

    from companion.offline.simulate import simulate
    from sitl_sim.plant.disturbance import ConstantDisturbance

    m = _sim1(long_hold=True)
    plant = dataclasses.replace(m.vehicle, m_l_kg=m.vehicle.m_l_kg * 1.3)
    res = simulate(_with_est(m, kind, True), controller=kind, plant_params=plant, plots=False,
                   disturbance=ConstantDisturbance(force_enu_n=(0.3, 0.0, 0.0)))
    assert res.completed
    hold = [r for r in res.rows if r["mode"] == "Hold"]
    t0 = float(hold[0]["t_s"])
    late = [float(r["pos_err_norm_m"]) for r in hold if float(r["t_s"]) >= t0 + 3.0]
    assert late and max(late) < 0.005


def test_kernel_is_exact_on_polynomials() -> None:
    """Σw = 1 and symmetric (no lag); the derivative weights give ȧ and ä of a polynomial a(t)."""
    offs, w0, w1, w2 = kernel_weights(0.3, 400)
    assert sum(w0) == pytest.approx(1.0)
    assert sum(w * s for w, s in zip(w0, offs, strict=True)) == pytest.approx(0.0, abs=1e-12)

    def a(s: float) -> float:
        return 1.0 + 2.0 * s + 3.0 * s * s

    assert sum(w * a(s) for w, s in zip(w1, offs, strict=True)) == pytest.approx(2.0, rel=1e-3)
    assert sum(w * a(s) for w, s in zip(w2, offs, strict=True)) == pytest.approx(6.0, rel=1e-3)


def test_preview_starts_tilting_before_an_acceleration_step_and_yields_to_a_changed_plan() -> None:
    def plan(t: float) -> Reference:
        ax = 0.5 if t >= 1.0 else 0.0
        dt = max(0.0, t - 1.0)
        return Reference(t, (0.5 * ax * dt * dt, 0.0, 1.0), (ax * dt, 0.0, 0.0), (ax, 0.0, 0.0))

    rec = _Recorder()
    pv = PreviewController(rec, 0.6)
    pv.set_source(plan)
    pv.update(_hover_state(0.8, 1.0), plan(0.8))
    assert rec.refs[-1].acc_enu_m_s2[0] > 0.0 and rec.refs[-1].jerk_enu_m_s3[0] > 0.0
    pv.update(_hover_state(0.5, 1.0), plan(0.5))  # the step is outside the window: unchanged
    assert rec.refs[-1].acc_enu_m_s2[0] == pytest.approx(0.0)
    moved = Reference(0.8, (0.0, 0.0, 1.2))  # the mode machine commands something else now
    pv.update(_hover_state(0.8, 1.0), moved)
    assert rec.refs[-1] is moved


def test_preview_on_paper_sim1_inner_loop() -> None:
    """Sim 1 (paper_sim1.yaml, Table I Track with its acceleration steps, inner-loop path): DQ with
    a 0.4 s preview window over the planned reference (replayed from a run without preview; the
    mode machine's plan) tracks within 0.01 m (measured 0.0049 m; 0.044 m without preview)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    script = root / "docs" / "experiments" / "issue10_control.py"
    spec = importlib.util.spec_from_file_location("issue10_control", script)
    assert spec is not None and spec.loader is not None
    exp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(exp)
    from companion.mission.load import load_mission
    from companion.offline.simulate import simulate

    m = load_mission(root / "config" / "missions" / "paper_sim1.yaml")
    base = simulate(m, controller="dq", plots=False, stop_after_mode="Track")
    res = exp.run_with_source(exp.with_options(m, "dq", {"preview": {"horizon_s": 0.4}}), "dq",
                              exp.source_from_rows(base.rows), stop_after_mode="Track")
    assert res.completed
    assert res.summary["track"]["load_pos_err_max_m"] < 0.01
