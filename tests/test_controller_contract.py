"""The controller contract (companion.control.base.Controller), run over EVERY controller the factory
builds: DQ pose, DQ load, geometric pose, geometric load, with default and paper gains.

Each must: satisfy the Protocol; return a Command whose every number is finite, whose attitude is a
unit quaternion and whose thrust is ≥ 0; be deterministic (same input → same output, across
calls, resets and fresh instances); hold hover at its equilibrium (level attitude, weight-sized
thrust, zero torque); and keep its debug values finite floats."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.base import Controller, ControllerSet
from companion.control.factory import KINDS, make_controller_set
from companion.control.gains import dq_gains_to_mapping, paper_gains
from companion.control.samples import random_inputs
from companion.model.state import CargoParams, CargoState, Command, Reference

PARAMS = CargoParams()
Z = (0.0, 0.0, 0.0)
I = (1.0, 0.0, 0.0, 0.0)

GAIN_SETS = {"default": None, "paper": dq_gains_to_mapping(paper_gains()),
             # the wrappers (integral action, preview without a source) keep the contract
             "estimation+preview": {"options": {"estimation": True, "preview": True}}}


def _sets() -> list[tuple[str, ControllerSet]]:
    out = []
    for kind in KINDS:
        for label, gains in GAIN_SETS.items():
            g = gains if kind == "dq" or gains is None or "options" in gains else {"match_dq": gains}
            out.append((f"{kind}-{label}", make_controller_set(kind, PARAMS, g)))
    return out


# fresh sets per test: the estimation wrappers carry state between calls (by design)
CASES = [
    pytest.param(i, role, id=f"{label}-{role}")
    for i, (label, _) in enumerate(_sets())
    for role in ("pose", "load")
]


def _random_state(rng: np.random.Generator) -> tuple[CargoState, Reference, Reference]:
    return random_inputs(rng, PARAMS)


def _check(cmd: Command) -> None:
    assert isinstance(cmd, Command)
    numbers = [*cmd.quat_wxyz, cmd.thrust_n, *cmd.body_rate_ff_flu_rad_s, *cmd.torque_flu_nm]
    assert len(numbers) == 11
    assert all(isinstance(x, float) and math.isfinite(x) for x in numbers), numbers
    assert math.sqrt(sum(x * x for x in cmd.quat_wxyz)) == pytest.approx(1.0, abs=1e-9)
    assert cmd.thrust_n >= 0.0
    for k, v in cmd.debug.items():
        assert isinstance(k, str) and isinstance(v, float) and math.isfinite(v), (k, v)


@pytest.mark.parametrize(("cs", "role"), CASES)
def test_contract_on_random_states(cs: int, role: str) -> None:
    ctl = getattr(_sets()[cs][1], role)
    assert isinstance(ctl, Controller)
    assert isinstance(ctl.name, str) and ctl.name
    rng = np.random.default_rng(1234)
    for _ in range(50):
        st, ref_uav, ref_load = _random_state(rng)
        ref = ref_uav if role == "pose" else ref_load
        a = ctl.update(st, ref)
        _check(a)
        b = ctl.update(st, ref)
        ctl.reset()
        c = ctl.update(st, ref)
        assert a == b == c  # Command equality ignores debug; compare it too
        assert a.debug == b.debug == c.debug


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("role", ["pose", "load"])
def test_fresh_instances_agree(kind: str, role: str) -> None:
    rng = np.random.default_rng(99)
    one = getattr(make_controller_set(kind, PARAMS, None), role)
    two = getattr(make_controller_set(kind, PARAMS, None), role)
    for _ in range(10):
        st, ref_uav, ref_load = _random_state(rng)
        ref = ref_uav if role == "pose" else ref_load
        assert one.update(st, ref) == two.update(st, ref)


@pytest.mark.parametrize(("cs", "role"), CASES)
def test_hover_equilibrium(cs: int, role: str) -> None:
    ctl = getattr(_sets()[cs][1], role)
    l = PARAMS.cable_length_m
    g = PARAMS.g_m_s2
    if role == "pose":
        st = CargoState(0.0, (1.0, -2.0, 0.2), Z, I, Z, (1.0, -2.0, 0.0), Z)
        ref = Reference(0.0, (1.0, -2.0, 0.2), target="uav")
        weight = PARAMS.m_v_kg * g
    else:
        st = CargoState(0.0, (1.0, -2.0, 1.0 + l), Z, I, Z, (1.0, -2.0, 1.0), Z)
        ref = Reference(0.0, (1.0, -2.0, 1.0), target="load")
        weight = PARAMS.m_total_kg * g
    cmd = ctl.update(st, ref)
    _check(cmd)
    assert cmd.thrust_n == pytest.approx(weight, rel=1e-9)
    w = cmd.quat_wxyz[0] if cmd.quat_wxyz[0] >= 0 else -cmd.quat_wxyz[0]
    assert w == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(cmd.torque_flu_nm, (0, 0, 0), atol=1e-9)
    np.testing.assert_allclose(cmd.body_rate_ff_flu_rad_s, (0, 0, 0), atol=1e-9)


def test_every_kind_is_covered() -> None:
    names = {getattr(cs, role).name for _, cs in _sets() for role in ("pose", "load")}
    assert names == {"dq_pose", "dq_load", "geometric_pose", "geometric_load"}
