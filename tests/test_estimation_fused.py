"""Integral action (companion.control.estimation) as one compiled call per step: a law that fuses
the estimate (`update_estimated`, with or without preview) gives, bit for bit, what the wrapper's
general path gives (the estimate's kernel, then the law's `command_parts`), the estimate's state
included; and that general path follows the equations of the estimation module's docstring,
checked here against a step written from them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.control.base import FusesEstimate
from companion.control.estimation import BiasEstimate, EstimationOptions, IntegralController
from companion.control.factory import KINDS, make_controller_set
from companion.control.preview import PreviewController
from companion.control.samples import random_inputs
from companion.model.state import CargoParams, CargoState, Command, Reference, Vec3

P = CargoParams()
KP, KV = (4.0, 5.0, 6.0), (3.0, 3.5, 4.0)


class _Unfused:
    """The law behind a wrapper that only passes `update`, `command_parts` and the force
    feed-forward on: the integral action takes its general path."""

    def __init__(self, law: object) -> None:
        self.law = law
        self.name = "unfused"

    def reset(self) -> None:
        self.law.reset()  # type: ignore[attr-defined]

    def update(self, state: CargoState, ref: Reference) -> Command:
        return self.law.update(state, ref)  # type: ignore[attr-defined,no-any-return]

    def command_parts(self, state, ref, acc_off, jerk_off, snap_off):  # type: ignore[no-untyped-def]
        return self.law.command_parts(state, ref, acc_off, jerk_off, snap_off)  # type: ignore[attr-defined]

    def set_uav_force_ff(self, force_enu_n: Vec3) -> None:
        if hasattr(self.law, "set_uav_force_ff"):
            self.law.set_uav_force_ff(force_enu_n)


def _source(t: float) -> Reference:
    """A load reference accelerating and turning (the preview's plan)."""
    return Reference(t, (0.3 * math.sin(t), 0.5 * t * t, 1.0 + 0.1 * t), (0.3 * math.cos(t), t, 0.1),
                     (-0.3 * math.sin(t), 1.0, 0.0), target="load")


def _wrapped(kind: str, role: str, opts: EstimationOptions, preview: bool, fused: bool) -> IntegralController:
    law = getattr(make_controller_set(kind, P), role)
    inner: object = law if fused else _Unfused(law)
    if preview:
        pv = PreviewController(inner, 0.4)  # type: ignore[arg-type]
        pv.set_source(_source)
        inner = pv
    m = P.m_v_kg if role == "pose" else P.m_total_kg
    return IntegralController(inner, KP, KV, m, P.g_m_s2, BiasEstimate(), opts,  # type: ignore[arg-type]
                              None if role == "pose" else P.m_v_kg)


def _bits(c: Command) -> tuple[bytes, list[tuple[str, bytes]]]:
    f = np.array((*c.quat_wxyz, c.thrust_n, *c.body_rate_ff_flu_rad_s, *c.torque_flu_nm))
    return f.tobytes(), [(k, np.float64(v).tobytes()) for k, v in c.debug.items()]


CASES = [(kind, role, obs, preview) for kind in KINDS for role in ("pose", "load") for obs in (2.0, 0.0)
         for preview in ((False, True) if role == "load" else (False,))]


@pytest.mark.parametrize("kind,role,observer_rad_s,preview", CASES)
def test_fused_step_is_the_general_path_to_the_bit(kind: str, role: str, observer_rad_s: float,
                                                   preview: bool) -> None:
    opts = EstimationOptions(observer_rad_s=observer_rad_s, error_clip_m=0.2, max_horizontal_m_s2=3.0)
    fused, general = (_wrapped(kind, role, opts, preview, f) for f in (True, False))
    inner = fused.inner
    assert isinstance(inner, FusesEstimate) and inner.fused_target is not None
    rng = np.random.default_rng(11)
    for k in range(60):
        if k == 30:  # a hand-over: a fresh integration clock, the estimate carried over
            fused.reset()
            general.reset()
        st, ru, rl = random_inputs(rng, P)
        t = 1.0 + 0.01 * k
        st = dataclasses.replace(st, t_s=t)
        ref = dataclasses.replace(ru if role == "pose" else (_source(t) if preview else rl), t_s=t)
        a, b = fused.update(st, ref), general.update(st, ref)
        assert _bits(a) == _bits(b), k  # values and the debug entries' order
        assert fused.estimate.x.tobytes() == general.estimate.x.tobytes()
    assert fused.estimate.sigma != 0.0 and fused.estimate.force_xy_n != (0.0, 0.0)  # it moved
    if preview:
        assert a.debug["preview_on"] == 1.0


class _Recorder:
    """A law that records the offsets it is given and asks for a fixed thrust."""

    name = "recorder"

    def __init__(self) -> None:
        self.offsets: list[tuple[Vec3, Vec3, Vec3]] = []

    def reset(self) -> None:
        return None

    def update(self, state: CargoState, ref: Reference) -> Command:
        raise AssertionError("the integral action uses command_parts")

    def command_parts(self, state, ref, acc_off, jerk_off, snap_off):  # type: ignore[no-untyped-def]
        self.offsets.append((acc_off, jerk_off, snap_off))
        return (1.0, 0.0, 0.0, 0.0), 7.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), {}


def _clip(x: float, c: float) -> float:
    return max(-c, min(c, x))


@pytest.mark.parametrize("observer_rad_s", [0.0, 2.0])
def test_estimate_follows_its_equations(observer_rad_s: float) -> None:
    """σ̇ = −k_i,z clip(e_z)/g and, without the observer, ḟ = −k_i m clip(e), with the
    offsets a = f/m, j = −k_i clip(e), s = −k_i ė inside the clip; with the observer
    p̂̇ = F + d̂, f = −d̂ = −L (p − p̂), no jerk or snap offsets; explicit Euler, clamped; the
    command's thrust is the law's × (1 + σ), F its horizontal part along the measured body z."""
    o = EstimationOptions(ki_ratio=0.2, error_clip_m=0.1, max_thrust_frac=0.3, max_horizontal_m_s2=0.8,
                          observer_rad_s=observer_rad_s)
    m, g = 0.9, 9.81
    ki = [0.2 * kp * kv for kp, kv in zip(KP, KV, strict=True)]
    law = _Recorder()
    est = BiasEstimate()
    ctl = IntegralController(law, KP, KV, m, g, est, o)  # pose-like: a UAV reference
    rng = np.random.default_rng(4)
    sigma, f, p_hat, force, t_last = 0.0, [0.0, 0.0], None, [0.0, 0.0], None
    for k in range(40):
        t = 0.01 * k
        pos = tuple(float(x) for x in rng.normal(size=3) * 0.08)
        vel = tuple(float(x) for x in rng.normal(size=3) * 0.3)
        ax = rng.normal(size=3) * 0.2
        q = np.array([1.0, *ax]) / math.sqrt(1.0 + float(ax @ ax))
        quat = tuple(float(x) for x in q)
        st = CargoState(t, pos, vel, quat, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # type: ignore[arg-type]
        ref = Reference(t, (0.0, 0.0, 0.0), (0.1, -0.1, 0.0), target="uav")
        cmd = ctl.update(st, ref)
        e = [pos[i] - ref.pos_enu_m[i] for i in range(3)]
        de = [vel[i] - ref.vel_enu_m_s[i] for i in range(2)]
        ec = [_clip(x, o.error_clip_m) for x in e]
        dt = 0.0 if t_last is None else t - t_last
        t_last = t
        if dt > 0.0:
            sigma = _clip(sigma - dt * ki[2] * ec[2] / g, o.max_thrust_frac)
            lim = o.max_horizontal_m_s2 * m
            mom = [m * vel[0], m * vel[1]]
            if observer_rad_s > 0.0:
                if p_hat is None:
                    p_hat = list(mom)
                else:
                    p_hat = [p_hat[i] + dt * (force[i] - f[i]) for i in range(2)]
                    f = [_clip(-observer_rad_s * (mom[i] - p_hat[i]), lim) for i in range(2)]
            else:
                f = [_clip(f[i] - dt * ki[i] * m * ec[i], lim) for i in range(2)]
        acc, jerk, snap = law.offsets[-1]
        assert est.sigma == pytest.approx(sigma, rel=1e-12, abs=1e-15)
        assert est.force_xy_n == pytest.approx(tuple(f), rel=1e-12, abs=1e-15)
        assert acc == pytest.approx((f[0] / m, f[1] / m, 0.0), rel=1e-12, abs=1e-15)
        if observer_rad_s > 0.0:
            assert jerk == (0.0, 0.0, 0.0) and snap == (0.0, 0.0, 0.0)
        else:
            assert jerk == pytest.approx((-ki[0] * ec[0], -ki[1] * ec[1], 0.0), rel=1e-12, abs=1e-15)
            want_s = [-ki[i] * de[i] if abs(e[i]) < o.error_clip_m else 0.0 for i in range(2)]
            assert snap == pytest.approx((*want_s, 0.0), rel=1e-12, abs=1e-15)
        assert cmd.thrust_n == pytest.approx(7.0 * (1.0 + sigma), rel=1e-12)
        w, x, y, z = quat
        force = [7.0 * 2.0 * (x * z + w * y), 7.0 * 2.0 * (y * z - w * x)]  # body z × the law's thrust
        assert cmd.debug["est_thrust_frac"] == est.sigma
    assert sigma != 0.0 and f != [0.0, 0.0]
