"""Trajectories: analytic derivatives against finite differences, joins, endpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.flight.trajectories import (
    PaperRaise,
    PaperTrack,
    PathTrajectory,
    TrajectoryError,
    Waypoints,
    circle_path,
    lemniscate_path,
    make_trajectory,
)

P0 = (0.3, -0.2, 0.9)


def levels(traj, t):
    r = traj.sample(t)
    return [
        np.array(v) for v in (r.pos_enu_m, r.vel_enu_m_s, r.acc_enu_m_s2, r.jerk_enu_m_s3, r.snap_enu_m_s4)
    ]


def check_fd(traj, times, h=1e-5, rtol=2e-5):
    """Each level k+1 equals the central difference of level k (scaled tolerance per level)."""
    for t in times:
        lo, hi, mid = levels(traj, t - h), levels(traj, t + h), levels(traj, t)
        for k in range(4):
            fd = (hi[k] - lo[k]) / (2 * h)
            scale = max(1.0, float(np.max(np.abs(mid[k + 1]))))
            np.testing.assert_allclose(
                fd, mid[k + 1], atol=rtol * scale * 10, rtol=rtol, err_msg=f"level {k + 1} at t={t}"
            )
        r_lo, r_hi, r = traj.sample(t - h), traj.sample(t + h), traj.sample(t)
        dyaw = math.remainder(r_hi.yaw_rad - r_lo.yaw_rad, 2 * math.pi) / (2 * h)
        assert dyaw == pytest.approx(r.yaw_rate_rad_s, abs=1e-5)


def test_hold_is_constant():
    tr = make_trajectory("hold", {"duration_s": 2.0}, P0, 0.4)
    assert tr.duration_s == 2.0
    for t in (-1.0, 0.0, 1.3, 5.0):
        r = tr.sample(t)
        assert r.pos_enu_m == P0 and r.vel_enu_m_s == (0.0, 0.0, 0.0) and r.yaw_rad == 0.4


def test_raise_literal_and_cosine():
    lit = PaperRaise.literal(P0)
    assert lit.climb_m == pytest.approx(3.0 / math.pi)  # ≈ 0.955 m, past H = 0.9
    check_fd(lit, np.linspace(0.05, 2.95, 13))
    # literal velocity profile is exactly 0.5 sin(πt/3)
    for t in (0.5, 1.5, 2.2):
        assert lit.sample(t).vel_enu_m_s[2] == pytest.approx(0.5 * math.sin(math.pi * t / 3))
    cos = PaperRaise.cosine(P0, 0.9)
    check_fd(cos, np.linspace(0.05, 2.95, 13))
    end = cos.sample(3.0)
    assert end.pos_enu_m == pytest.approx((P0[0], P0[1], P0[2] + 0.9))
    assert end.vel_enu_m_s == (0.0, 0.0, 0.0)
    assert cos.sample(1.5).vel_enu_m_s[2] == pytest.approx(0.45 * math.pi / 3)  # peak 0.47 m/s
    # position and velocity continuous at both ends, acceleration steps (documented)
    for t in (0.0, 3.0):
        a, b = cos.sample(t - 1e-9), cos.sample(t + 1e-9)
        assert a.pos_enu_m == pytest.approx(b.pos_enu_m, abs=1e-8)
        assert a.vel_enu_m_s == pytest.approx(b.vel_enu_m_s, abs=1e-8)
    assert cos.sample(1e-9).acc_enu_m_s2[2] == pytest.approx(0.45 * (math.pi / 3) ** 2, rel=1e-6)


def test_track_table1():
    tr = make_trajectory("paper_table1", {}, P0)
    assert isinstance(tr, PaperTrack) and tr.duration_s == 6.0
    check_fd(tr, [t for t in np.linspace(0.05, 5.95, 25) if abs(t - 3.0) > 1e-3])
    end = tr.sample(6.0).pos_enu_m
    np.testing.assert_allclose(np.subtract(end, P0), [12 / math.pi, 6 / math.pi, 3 / math.pi], rtol=1e-12)
    # velocities are the table's, z clipped at zero on the second half
    for t in (1.0, 2.5, 4.0, 5.5):
        v = tr.sample(t).vel_enu_m_s
        assert v[0] == pytest.approx(math.sin(math.pi * t / 6))
        assert v[1] == pytest.approx(0.5 * math.sin(math.pi * t / 6))
        assert v[2] == pytest.approx(max(0.0, 0.5 * math.sin(math.pi * t / 3)), abs=1e-12)
    # position continuous through the z kink at t = 3, velocity too (acceleration steps)
    a, b = tr.sample(3 - 1e-9), tr.sample(3 + 1e-9)
    np.testing.assert_allclose(a.pos_enu_m, b.pos_enu_m, atol=1e-8)
    np.testing.assert_allclose(a.vel_enu_m_s, b.vel_enu_m_s, atol=1e-8)
    assert a.acc_enu_m_s2[2] == pytest.approx(-math.pi / 6, rel=1e-6) and b.acc_enu_m_s2[2] == 0.0


def _kernel(s, tau):
    u = np.clip(s / tau, 0.0, 1.0)
    return 140.0 / tau * u**3 * (1 - u) ** 3


def test_track_blend_zero_is_the_literal_table1():
    lit = make_trajectory("paper_table1", {}, P0)
    zero = make_trajectory("paper_table1", {"blend_s": 0}, P0)
    assert zero.duration_s == lit.duration_s == 6.0
    for t in np.linspace(-0.5, 6.5, 71):
        assert zero.sample(float(t)) == lit.sample(float(t))


@pytest.mark.parametrize("tau", [0.5, 1.0])
def test_track_blended_derivatives_continuity_and_displacement(tau):
    tr = make_trajectory("paper_table1", {"blend_s": tau}, P0)
    lit = make_trajectory("paper_table1", {}, P0)
    assert isinstance(tr, PaperTrack) and tr.duration_s == pytest.approx(6.0 + tau)
    # analytic derivatives to snap agree with finite differences everywhere, kinks included
    kinks = (0.01, tau / 2, 3.0, 3.0 + tau / 2, 6.0 + tau / 2)
    times = sorted({*np.linspace(-0.1, 6.0 + tau + 0.1, 37), *kinks})
    check_fd(tr, [float(t) for t in times])
    # every level continuous at the blend ends and at the literal kinks (0, T/2, T and + tau)
    for tb in (0.0, tau, 3.0, 3.0 + tau, 6.0, 6.0 + tau):
        a, b = levels(tr, tb - 1e-9), levels(tr, tb + 1e-9)
        for k in range(5):
            np.testing.assert_allclose(a[k], b[k], atol=1e-6, err_msg=f"level {k} at {tb}")
    # starts at rest at the start point, ends at rest at exactly the literal end point (∫k = 1)
    r0 = tr.sample(0.0)
    assert r0.pos_enu_m == pytest.approx(P0, abs=1e-15) and max(map(abs, r0.acc_enu_m_s2)) < 1e-12
    end = tr.sample(6.0 + tau)
    np.testing.assert_allclose(end.pos_enu_m, lit.sample(6.0).pos_enu_m, rtol=0, atol=1e-12)
    for v in (end.vel_enu_m_s, end.acc_enu_m_s2, end.jerk_enu_m_s3, end.snap_enu_m_s4):
        assert max(map(abs, v)) < 1e-12
    assert tr.sample(7.5).pos_enu_m == pytest.approx(end.pos_enu_m, abs=1e-12)
    # the acceleration step of the literal profile (π/6 m/s² in x at t = 0) becomes a ramp inside
    # [0, π/6] whose jerk is at most the step times the kernel's peak (35/16)/tau
    ax = [tr.sample(t).acc_enu_m_s2[0] for t in np.linspace(0.0, tau, 21)]
    assert all(0.0 <= a <= math.pi / 6 + 1e-12 for a in ax)
    assert ax[:6] == sorted(ax[:6])
    jx = [tr.sample(t).jerk_enu_m_s3[0] for t in np.linspace(0.0, tau, 41)]
    assert max(jx) <= math.pi / 6 * 35 / 16 / tau + 1e-12 and max(jx) > 0.8 * math.pi / 6 * 35 / 16 / tau
    # an independent check: brute-force convolution of the literal position and acceleration
    s = np.linspace(0.0, tau, 40001)
    wk = _kernel(s, tau) * (s[1] - s[0])
    wk[0] *= 0.5
    wk[-1] *= 0.5
    for t in (0.2, 0.45, 2.9, 3.3, 5.8, 6.0 + 0.7 * tau):
        p = np.array([lit.sample(float(t - x)).pos_enu_m for x in s])
        a = np.array([lit.sample(float(t - x)).acc_enu_m_s2 for x in s])
        r = tr.sample(t)
        np.testing.assert_allclose(r.pos_enu_m, wk @ p, atol=1e-8)
        np.testing.assert_allclose(r.acc_enu_m_s2, wk @ a, atol=2e-5)  # a steps: trapezoid O(h)


def test_paper_sim1_smoothed_mission_is_sim1_with_the_blend():
    from pathlib import Path

    from companion.mission.load import load_mission

    root = Path(__file__).resolve().parents[1] / "config" / "missions"
    smooth, sim1 = load_mission(root / "paper_sim1_smoothed.yaml"), load_mission(root / "paper_sim1.yaml")
    assert smooth.phases.track.trajectory == "paper_table1"
    assert dict(smooth.phases.track.params) == {"blend_s": 0.5}
    assert dict(sim1.phases.track.params) == {}
    assert smooth.phases.setup == sim1.phases.setup and smooth.phases.raise_ == sim1.phases.raise_


@pytest.mark.parametrize("kind", ["min_jerk", "min_snap"])
def test_waypoints(kind):
    pts = [[1.0, 0.0, 1.0], [1.0, 2.0, 1.5], [0.0, 2.0, 0.5]]
    tr = make_trajectory("waypoints", {"points_enu_m": pts, "kind": kind, "speed_m_s": 0.8}, P0)
    assert isinstance(tr, Waypoints)
    joins = np.cumsum(tr.durations_s)
    times = [t for t in np.linspace(0.01, tr.duration_s - 0.01, 40) if np.min(np.abs(joins - t)) > 1e-3]
    check_fd(tr, times)
    # peak speed per segment equals the requested speed (segments longer than the minimum)
    for i, d in enumerate(tr.durations_s):
        t_mid = (joins[i - 1] if i else 0.0) + d / 2
        assert np.linalg.norm(tr.sample(t_mid).vel_enu_m_s) == pytest.approx(0.8, rel=1e-9)
    # endpoints and joins: each point reached at rest; min_snap also zero acceleration and jerk
    assert tr.sample(0.0).pos_enu_m == P0
    for t, p in zip(joins, pts):
        for eps in (-1e-9, 1e-9):
            r = tr.sample(t + eps)
            np.testing.assert_allclose(r.pos_enu_m, p, atol=1e-7)
            np.testing.assert_allclose(r.vel_enu_m_s, 0.0, atol=1e-6)
            np.testing.assert_allclose(r.acc_enu_m_s2, 0.0, atol=1e-4)
            if kind == "min_snap":
                np.testing.assert_allclose(r.jerk_enu_m_s3, 0.0, atol=1e-2)
    assert tr.sample(tr.duration_s + 1.0).pos_enu_m == tuple(pts[-1])


def test_waypoints_relative_durations_and_dwell():
    tr = make_trajectory(
        "waypoints", {"points_enu_m": [[0, 0, 1]], "relative": True, "durations_s": [2.0], "dwell_s": 0.5}, P0
    )
    assert tr.duration_s == pytest.approx(2.5)
    assert tr.sample(2.2).pos_enu_m == pytest.approx((P0[0], P0[1], P0[2] + 1))
    assert tr.sample(1.0).pos_enu_m[2] == pytest.approx(P0[2] + 0.5)  # symmetric blend


@pytest.mark.parametrize(
    "kind,yaw_mode",
    [("circle", "fixed"), ("circle", "tangent"), ("lemniscate", "tangent"), ("lemniscate", "fixed")],
)
def test_closed_curves(kind, yaw_mode):
    params = {"period_s": 6.0, "turns": 1.5, "ramp_s": 2.0, "heading_deg": 30.0, "yaw_mode": yaw_mode}
    tr = make_trajectory(kind, params, P0, 0.2)
    assert isinstance(tr, PathTrajectory) and tr.duration_s == pytest.approx(11.0)
    check_fd(tr, np.linspace(0.01, tr.duration_s - 0.01, 50))
    # starts and ends at rest, continuous snap at the ramp joins
    for t in (0.0, tr.duration_s):
        r = tr.sample(t)
        for v in (r.vel_enu_m_s, r.acc_enu_m_s2, r.jerk_enu_m_s3, r.snap_enu_m_s4):
            np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.sample(0.0).pos_enu_m, P0, atol=1e-12)
    for t in (2.0, tr.duration_s - 2.0):
        a, b = levels(tr, t - 1e-9), levels(tr, t + 1e-9)
        for k in range(5):
            np.testing.assert_allclose(a[k], b[k], atol=1e-5)
    if yaw_mode == "fixed":
        assert tr.sample(3.0).yaw_rad == 0.2


def test_circle_geometry():
    tr = make_trajectory("circle", {"radius_m": 1.5, "period_s": 10.0, "turns": 2}, P0)
    centre = np.add(P0, [-1.5, 0.0, 0.0])
    for t in np.linspace(0, tr.duration_s, 30):
        assert np.linalg.norm(np.subtract(tr.sample(t).pos_enu_m, centre)) == pytest.approx(1.5)
    # cruise speed r ω
    assert np.linalg.norm(tr.sample(6.0).vel_enu_m_s) == pytest.approx(1.5 * 2 * math.pi / 10.0)
    # closes on itself after whole turns
    np.testing.assert_allclose(tr.sample(tr.duration_s).pos_enu_m, P0, atol=1e-9)


def test_lemniscate_shape():
    f = lemniscate_path(2.0)
    for th in np.linspace(0, 2 * math.pi, 17):
        x, y, _ = f(th)[0]
        assert y == pytest.approx(x * math.cos(th))  # Gerono: y = x cos θ, x = a sin θ
    assert circle_path(1.0)(0.0)[0] == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "kind,params,field",
    [
        ("spiral", {}, "type"),
        ("circle", {"radius": 1.0}, "radius"),
        ("circle", {"radius_m": -1.0}, "radius_m"),
        ("circle", {"ramp_s": 20.0}, "ramp_s"),
        ("circle", {"yaw_mode": "sideways"}, "yaw_mode"),
        ("waypoints", {}, "points_enu_m"),
        ("waypoints", {"points_enu_m": [[0, 0]]}, "points_enu_m[0]"),
        ("waypoints", {"points_enu_m": [[0, 0, 1]], "durations_s": [1, 2]}, "durations_s"),
        ("waypoints", {"points_enu_m": [[0, 0, 1]], "kind": "cubic"}, "kind"),
        ("paper_table1", {"duration_s": 0}, "duration_s"),
        ("paper_table1", {"blend_s": -0.1}, "blend_s"),
        ("paper_table1", {"blend_s": 3.5}, "blend_s"),
        ("paper_table1", {"blend_s": "soft"}, "blend_s"),
        ("lemniscate", {"period_s": "fast"}, "period_s"),
    ],
)
def test_bad_params(kind, params, field):
    with pytest.raises(TrajectoryError) as ei:
        make_trajectory(kind, params, P0)
    assert ei.value.field == field


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_coord = st.floats(-5.0, 5.0, allow_nan=False)
_point = st.tuples(_coord, _coord, st.floats(0.0, 5.0, allow_nan=False))


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(_point, min_size=1, max_size=5),
    speed=st.floats(0.2, 3.0),
    kind=st.sampled_from(["min_jerk", "min_snap"]),
)
def test_waypoints_properties(pts, speed, kind):
    """Any waypoint list: starts at the start, reaches every point at rest, never exceeds the
    requested peak speed, position continuous everywhere."""
    tr = make_trajectory(
        "waypoints", {"points_enu_m": [list(p) for p in pts], "speed_m_s": speed, "kind": kind}, P0
    )
    assert tr.sample(0.0).pos_enu_m == P0
    joins = np.cumsum(tr.durations_s)
    for t, p in zip(joins, pts):
        np.testing.assert_allclose(tr.sample(t).pos_enu_m, p, atol=1e-9)
        np.testing.assert_allclose(tr.sample(t - 1e-9).vel_enu_m_s, 0.0, atol=1e-6)
    ts = np.linspace(0.0, tr.duration_s, 400)
    speeds = [np.linalg.norm(tr.sample(t).vel_enu_m_s) for t in ts]
    assert max(speeds) <= speed * (1 + 1e-9)
    pos = np.array([tr.sample(t).pos_enu_m for t in ts])
    step = np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1))
    assert step <= speed * (ts[1] - ts[0]) * (1 + 1e-6) + 1e-12


@settings(max_examples=30, deadline=None)
@given(
    kind=st.sampled_from(["circle", "lemniscate"]),
    size=st.floats(0.2, 3.0),
    period=st.floats(2.0, 20.0),
    turns=st.floats(0.5, 3.0),
    heading=st.floats(-180, 180),
)
def test_closed_curve_properties(kind, size, period, turns, heading):
    key = "radius_m" if kind == "circle" else "half_width_m"
    ramp = min(2.0, turns * period)
    tr = make_trajectory(
        kind,
        {
            key: size,
            "period_s": period,
            "turns": turns,
            "ramp_s": ramp,
            "heading_deg": heading,
            "yaw_mode": "tangent",
        },
        P0,
    )
    np.testing.assert_allclose(tr.sample(0.0).pos_enu_m, P0, atol=1e-12)
    end = tr.sample(tr.duration_s)
    np.testing.assert_allclose(end.vel_enu_m_s, 0.0, atol=1e-12)
    # stays in its plane and within its size of the start
    for t in np.linspace(0, tr.duration_s, 50):
        p = np.subtract(tr.sample(t).pos_enu_m, P0)
        assert abs(p[2]) < 1e-12 and np.linalg.norm(p) <= 2 * size + 1e-9


def test_yaw_blend():
    from companion.flight.trajectories import YawBlend, blend_yaw_from

    tr = make_trajectory("lemniscate", {"yaw_mode": "tangent"}, P0)
    assert tr.sample(0.0).yaw_rad == pytest.approx(math.pi / 4)
    b = blend_yaw_from(tr, -3.0)  # wraps the shorter way: −3 − π/4 + 2π ≈ 2.5 rad
    assert isinstance(b, YawBlend) and b.delta_rad == pytest.approx(2 * math.pi - 3.0 - math.pi / 4)
    assert math.remainder(b.sample(0.0).yaw_rad + 3.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    check_fd(b, np.linspace(0.01, b.blend_s + 1.0, 30))
    # after the blend it is the inner trajectory; peak extra yaw rate 1 rad/s
    assert b.sample(b.blend_s + 0.1) == tr.sample(b.blend_s + 0.1)
    extra = [
        abs(b.sample(t).yaw_rate_rad_s - tr.sample(t).yaw_rate_rad_s) for t in np.linspace(0, b.blend_s, 200)
    ]
    assert max(extra) == pytest.approx(1.0, rel=1e-3)
    assert blend_yaw_from(tr, math.pi / 4) is tr


def _every_kind():
    from companion.flight.trajectories import Hold, blend_yaw_from

    return [
        Hold(P0, 2.0, 0.4, "uav"),
        PaperRaise.cosine(P0, 0.9, 3.0, 0.2),
        PaperTrack(P0),
        PaperTrack(P0, blend_s=1.0),
        Waypoints(P0, ((1.0, 0.0, 1.0), (1.0, 2.0, 1.5)), (2.0, 3.0), "min_jerk", 0.5, 0.0, "segment"),
        Waypoints.from_speed(P0, [(0.0, 0.0, 0.3)], 0.5, "min_snap", yaw_rad=0.1, target="uav"),
        make_trajectory("circle", {"radius_m": 1.0, "period_s": 8.0, "yaw_mode": "tangent"}, P0, 0.0),
        blend_yaw_from(make_trajectory("lemniscate", {"half_width_m": 1.0, "period_s": 10.0,
                                                      "yaw_mode": "tangent"}, P0, 0.0), 1.0),
    ]


@pytest.mark.parametrize("traj", _every_kind(), ids=lambda t: type(t).__name__)
def test_a_stamped_sample_is_the_sample_on_another_clock(traj):
    """sample(t, stamp_s) is sample(t) with Reference.t_s = stamp_s, nothing else changed (the
    mode machine stamps its references on its own clock that way)."""
    import dataclasses
    import pickle

    for t in (-0.5, 0.0, 0.37, 1.9, 2.5, 4.2, traj.duration_s, traj.duration_s + 1.0):
        r = traj.sample(t)
        assert r.t_s == t
        assert traj.sample(t, 100.0 + t) == dataclasses.replace(r, t_s=100.0 + t)
        assert traj.sample(t, None) == r
    # the constants Waypoints derives once survive a copy and a pickle (Monte Carlo workers)
    copies = [dataclasses.replace(traj)]
    if isinstance(traj, Waypoints):
        copies.append(pickle.loads(pickle.dumps(traj)))
    for other in copies:
        assert other.duration_s == traj.duration_s
        assert all(other.sample(t) == traj.sample(t) for t in (0.0, 0.8, 2.2, 3.9))


def test_waypoints_with_an_absurd_duration_build_and_fail_only_where_they_sample():
    """Duration powers derived at construction must not raise there (a mission loader builds the
    trajectory to check it): as before, only a sample inside the segment overflows."""
    w = Waypoints(P0, ((1.0, 0.0, 1.0),), (1e80,))
    assert w.sample(-1.0).pos_enu_m == P0 and w.duration_s == 1e80
    with pytest.raises(OverflowError):
        w.sample(1.0)


@pytest.mark.parametrize("traj", _every_kind(), ids=lambda t: type(t).__name__)
def test_a_window_fill_is_the_samples_to_the_last_bit(traj):
    """fill_pva's rows are sample(max(0, t + offset − t0))'s position, velocity and acceleration,
    bit for bit (signed zeros too), before the start, inside, across the end and beyond."""
    offs = np.array([-0.31 + 0.0137 * k for k in range(60)])
    for t, t0 in ((0.2, 0.0), (3.3, 1.1), (traj.duration_s + 0.05, 0.25), (50.0, 48.7), (-1.0, 0.0)):
        out = np.full((offs.shape[0] + 4, 9), np.nan)
        traj.fill_pva(t, offs, 2, 2 + offs.shape[0] - 10, t0, out)
        for k in range(2, 2 + offs.shape[0] - 10):
            t_abs = t + float(offs[k])
            r = traj.sample(max(0.0, t_abs - t0), t_abs)
            want = np.array((*r.pos_enu_m, *r.vel_enu_m_s, *r.acc_enu_m_s2))
            assert out[k].tobytes() == want.tobytes(), (t, t0, k)
        assert np.isnan(out[:2]).all() and np.isnan(out[2 + offs.shape[0] - 10:]).all()  # only rows i..j
