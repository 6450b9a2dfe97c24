"""The flight envelope per step (companion.flight.limits.Envelope): it skips the acos/sqrt of a
test that is clearly inside its limit, so it is held here to the plain tests, written from their
definitions, on states spread around every limit and on states one float away from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.flight.limits import Envelope, limit_exceeded
from companion.mission.schema import Geofence, Limits
from companion.model.state import CargoState

LIM = Limits(tilt_max_deg=35.0, swing_max_deg=30.0, speed_max_m_s=2.0,
             geofence=Geofence((-5.0, -5.0, -0.5), (5.0, 5.0, 6.0)))


def plain(s: CargoState, lim: Limits, hangs: bool) -> str | None:
    """Which limit breaks, from the definitions: the angle of body z from up, |v|, the fence, the
    angle of the cable (load → UAV) from up."""
    _, x, y, _ = s.uav_quat_wxyz
    bz = 1.0 - 2.0 * (x * x + y * y)  # (R e3)·e3
    if math.degrees(math.acos(max(-1.0, min(1.0, bz)))) > lim.tilt_max_deg:
        return "tilt"
    if math.sqrt(sum(c * c for c in s.uav_vel_enu_m_s)) > lim.speed_max_m_s:
        return "UAV speed"
    if math.sqrt(sum(c * c for c in s.load_vel_enu_m_s)) > lim.speed_max_m_s:
        return "load speed"
    lo, hi = lim.geofence.min_enu_m, lim.geofence.max_enu_m
    for who, p in (("UAV at", s.uav_pos_enu_m), ("load at", s.load_pos_enu_m)):
        if not all(lo[i] <= p[i] <= hi[i] for i in range(3)):
            return who
    if hangs:
        d = [a - b for a, b in zip(s.uav_pos_enu_m, s.load_pos_enu_m, strict=True)]
        n = math.sqrt(sum(c * c for c in d))
        if n > 1e-9 and math.degrees(math.acos(max(-1.0, min(1.0, d[2] / n)))) > lim.swing_max_deg:
            return "swing"
    return None


def state(q=(1.0, 0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), vl=(0.0, 0.0, 0.0), uav=(0.0, 0.0, 1.3),
          load=(0.0, 0.0, 1.0)) -> CargoState:
    return CargoState(0.0, uav, v, q, (0.0, 0.0, 0.0), load, vl)


def tilted(angle_deg: float, yaw: float = 0.3) -> tuple[float, float, float, float]:
    """Tilt about a horizontal axis at `yaw`."""
    h = 0.5 * math.radians(angle_deg)
    return (math.cos(h), math.sin(h) * math.cos(yaw), math.sin(h) * math.sin(yaw), 0.0)


def check(s: CargoState, hangs: bool) -> None:
    env = Envelope(LIM)
    got = env.exceeded(s, load_hangs=hangs)
    want = plain(s, LIM, hangs)
    assert (got is None) == (want is None), (got, want)
    if want is not None:
        assert got is not None and got.startswith(want)
        assert got == limit_exceeded(s, LIM, load_hangs=hangs)


def test_random_states_around_every_limit_decide_as_the_plain_tests():
    rng = np.random.default_rng(7)
    for _ in range(3000):
        q = tilted(float(rng.uniform(0.0, 60.0)), float(rng.uniform(-3.0, 3.0)))
        v = tuple(float(c) for c in rng.uniform(-1.5, 1.5, 3))
        vl = tuple(float(c) for c in rng.uniform(-1.5, 1.5, 3))
        load = tuple(float(c) for c in rng.uniform(-5.5, 5.5, 3))
        sw = math.radians(float(rng.uniform(0.0, 50.0)))
        uav = (load[0] + 0.3 * math.sin(sw), load[1], load[2] + 0.3 * math.cos(sw))
        for hangs in (False, True):
            check(state(q, v, vl, uav, load), hangs)


@pytest.mark.parametrize("towards", [-math.inf, math.inf])
def test_one_float_from_each_limit(towards):
    """At the limit the plain test holds (>), one float beyond it breaks: Envelope agrees, so the
    margin under which it skips the exact test never reaches the limit itself."""
    vmax = LIM.speed_max_m_s
    for k in range(-3, 4):
        speed = vmax
        for _ in range(abs(k)):
            speed = math.nextafter(speed, math.inf if k > 0 else -math.inf)
        for axis in range(3):
            v = tuple(speed if i == axis else 0.0 for i in range(3))
            check(state(v=v), True)
            check(state(vl=v), True)
    def swung(a: float) -> CargoState:
        r = math.radians(a)
        return state(uav=(0.3 * math.sin(r), 0.0, 1.0 + 0.3 * math.cos(r)))

    for limit, make in ((LIM.tilt_max_deg, lambda a: state(q=tilted(a))), (LIM.swing_max_deg, swung)):
        a = limit
        for _ in range(40):  # walk across the limit float by float (in the angle given)
            check(make(a), True)
            a = math.nextafter(a, towards)
        for delta in (1e-12, 1e-10, 1e-8, 1e-6):
            check(make(limit - delta), True)
            check(make(limit + delta), True)


def test_a_non_positive_limit_always_runs_the_exact_test():
    lim = Limits(tilt_max_deg=0.0, swing_max_deg=0.0, speed_max_m_s=0.0,
                 geofence=Geofence((-5.0, -5.0, -0.5), (5.0, 5.0, 6.0)))
    env = Envelope(lim)
    assert env.exceeded(state(), load_hangs=True) is None  # level, still, hanging straight: all at 0
    assert (env.exceeded(state(q=tilted(0.01)), load_hangs=True) or "").startswith("tilt")
    assert (env.exceeded(state(v=(1e-9, 0.0, 0.0)), load_hangs=True) or "").startswith("UAV speed")
