"""The app's failsafes (stale telemetry per source) and the one flight envelope
(companion.flight.limits: tilt, swing in the hanging phases only, speed, geofence)."""

from __future__ import annotations

import math

import pytest

from companion.algebra.quaternion import Quaternion
from companion.app.failsafe import FailsafeMonitor
from companion.flight.limits import limit_exceeded, tilt_deg
from companion.mission.schema import Failsafes, Geofence, Limits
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
    m = FailsafeMonitor(Failsafes(telemetry_timeout_s=0.3, load_timeout_s=0.2, action="land"))
    assert m.check_staleness(FRESH) is None
    t = m.check_staleness({**FRESH, "position": 0.31})
    assert t is not None and t.kind == "telemetry_timeout" and t.action == "land"
    t = m.check_staleness({**FRESH, "load": 0.25})
    assert t is not None and t.kind == "load_timeout"
    assert m.check_staleness({**FRESH, "load": 0.19}) is None
    # never received counts as stale
    t = m.check_staleness({"attitude": math.inf, "position": 0.0, "load": 0.0})
    assert t is not None and t.kind == "telemetry_timeout"


def test_limits():
    lim = Limits(tilt_max_deg=30, swing_max_deg=20, speed_max_m_s=2.0,
                 geofence=Geofence(min_enu_m=(-1, -1, -0.5), max_enu_m=(1, 1, 2)))
    q40 = Quaternion.from_axis_angle((1.0, 0.0, 0.0), math.radians(40)).as_tuple()
    assert limit_exceeded(state(), lim, load_hangs=True) is None
    assert "tilt" in (limit_exceeded(state(q=q40), lim, load_hangs=True) or "")
    assert "UAV speed" in (limit_exceeded(state(v=(0.0, 2.5, 0.0)), lim, load_hangs=True) or "")
    assert "load speed" in (limit_exceeded(state(vl=(2.1, 0.0, 0.0)), lim, load_hangs=True) or "")
    out = state(uav=(1.2, 0.0, 1.0), load=(0.9, 0.0, 0.7))
    assert "UAV at" in (limit_exceeded(out, lim, load_hangs=True) or "")
    assert "load at" in (limit_exceeded(state(load=(0.0, 0.0, -0.6)), lim, load_hangs=True) or "")
    # swing only while the load hangs: a sideways cable at the start of Setup is normal
    side = state(uav=(0.3, 0.0, 0.7), load=(0.0, 0.0, 0.7))
    assert limit_exceeded(side, lim, load_hangs=False) is None
    assert "swing" not in (limit_exceeded(side, lim, load_hangs=False) or "")  # Pull: slanting is normal
    assert "swing 90.0" in (limit_exceeded(side, lim, load_hangs=True) or "")
    tilted25 = state(uav=(0.3 * math.sin(math.radians(25)), 0.0, 0.7 + 0.3 * math.cos(math.radians(25))))
    assert "swing" in (limit_exceeded(tilted25, lim, load_hangs=True) or "")
    tilted15 = state(uav=(0.3 * math.sin(math.radians(15)), 0.0, 0.7 + 0.3 * math.cos(math.radians(15))))
    assert limit_exceeded(tilted15, lim, load_hangs=True) is None


def test_bad_action_rejected():
    with pytest.raises(ValueError):
        FailsafeMonitor(Failsafes(action="explode"))
