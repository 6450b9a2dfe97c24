"""Failsafe checks: timeouts per source, tilt, swing (taut phases only), speed, geofence."""

from __future__ import annotations

import math

import pytest

from companion.algebra.quaternion import Quaternion
from companion.app.failsafe import FailsafeConfig, FailsafeMonitor, Limits, tilt_deg
from companion.model.state import CargoState


def state(
    uav=(0.0, 0.0, 1.0), load=(0.0, 0.0, 0.7), q=(1.0, 0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), vl=(0.0, 0.0, 0.0)
):
    return CargoState(0.0, uav, v, q, (0.0, 0.0, 0.0), load, vl)


FRESH = {"attitude": 0.01, "position": 0.01, "load": 0.01}


def test_tilt_of_known_rotations():
    assert tilt_deg((1.0, 0.0, 0.0, 0.0)) == pytest.approx(0.0)
    q = Quaternion.from_axis_angle((0.0, 1.0, 0.0), math.radians(30)).as_tuple()
    assert tilt_deg(q) == pytest.approx(30.0)
    qyaw = Quaternion.from_axis_angle((0.0, 0.0, 1.0), 2.0).as_tuple()
    assert tilt_deg(qyaw) == pytest.approx(0.0, abs=1e-6)


def test_timeouts_per_source():
    m = FailsafeMonitor(config=FailsafeConfig(telemetry_timeout_s=0.3, load_timeout_s=0.2, action="land"))
    assert m.check(state(), FRESH, "track") is None
    t = m.check(state(), {**FRESH, "position": 0.31}, "track")
    assert t.kind == "telemetry_timeout" and t.action == "land"
    t = m.check(state(), {**FRESH, "load": 0.25}, "track")
    assert t.kind == "load_timeout"
    assert m.check(state(), {**FRESH, "load": 0.19}, "track") is None
    # never received counts as stale
    assert (
        m.check(None, {"attitude": math.inf, "position": 0.0, "load": 0.0}, "setup").kind
        == "telemetry_timeout"
    )


def test_limits():
    m = FailsafeMonitor(
        Limits(
            tilt_max_deg=30,
            swing_max_deg=20,
            speed_max_m_s=2.0,
            geofence_min_enu_m=(-1, -1, -0.5),
            geofence_max_enu_m=(1, 1, 2),
        )
    )
    q40 = Quaternion.from_axis_angle((1.0, 0.0, 0.0), math.radians(40)).as_tuple()
    assert m.check(state(q=q40), FRESH, "track").kind == "tilt"
    assert m.check(state(v=(0.0, 2.5, 0.0)), FRESH, "track").kind == "speed"
    assert m.check(state(vl=(2.1, 0.0, 0.0)), FRESH, "track").kind == "speed"
    assert m.check(state(uav=(1.2, 0.0, 1.0), load=(0.9, 0.0, 0.7)), FRESH, "track").kind == "geofence"
    assert m.check(state(load=(0.0, 0.0, -0.6)), FRESH, "track").kind == "geofence"
    # swing only in taut phases: sideways cable at the start of Setup is normal
    assert m.check(state(), FRESH, "setup", swing_deg=90.0) is None
    assert m.check(state(), FRESH, "Track", swing_deg=25.0).kind == "swing"
    assert m.check(state(), FRESH, "track", swing_deg=15.0) is None


def test_bad_action_rejected():
    with pytest.raises(ValueError):
        FailsafeMonitor(config=FailsafeConfig(action="explode"))
