"""The state types (companion.model.state) set their slots in a hand-written __init__ (cheaper
per control step than the generated one): they must stay the frozen dataclasses they were."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import pytest

from companion.model.state import ZERO3, CargoState, Command, Reference

STATE = CargoState(0.5, (1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.2),
                   (1.0, 2.0, 2.7), (0.0, 0.1, 0.0))


@pytest.mark.parametrize("obj", [STATE, Reference(1.0, (0.0, 0.0, 1.0), yaw_rad=0.3, target="uav"),
                                 Command((1.0, 0.0, 0.0, 0.0), 7.0, torque_flu_nm=(0.0, 0.1, 0.0),
                                         debug={"e": 1.0})], ids=lambda o: type(o).__name__)
def test_frozen_dataclass_behaviour(obj):
    fields = dataclasses.fields(obj)
    values = {f.name: getattr(obj, f.name) for f in fields}
    assert type(obj)(**values) == obj  # keyword construction gives every field back
    assert type(obj)(*values.values()) == obj
    for f in fields:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, f.name, values[f.name])
    assert pickle.loads(pickle.dumps(obj)) == obj
    assert copy.deepcopy(obj) == obj
    first = fields[0].name
    moved = dataclasses.replace(obj, **{first: values[first]})
    assert moved == obj and moved is not obj
    assert repr(obj).startswith(type(obj).__name__ + "(" + first + "=")


def test_defaults_and_equality():
    r = Reference(2.0, (1.0, 0.0, 0.0))
    assert (r.vel_enu_m_s, r.snap_enu_m_s4, r.yaw_rad, r.yaw_rate_rad_s, r.target) == (ZERO3, ZERO3, 0.0, 0.0,
                                                                                       "load")
    assert r != dataclasses.replace(r, target="uav") and hash(r) == hash(Reference(2.0, (1.0, 0.0, 0.0)))
    assert dataclasses.replace(STATE, t_s=1.0).t_s == 1.0 and STATE.t_s == 0.5
    a, b = Command((1.0, 0.0, 0.0, 0.0), 1.0), Command((1.0, 0.0, 0.0, 0.0), 1.0)
    assert a.debug == {} and a.debug is not b.debug  # each command its own debug dict
    assert a == Command((1.0, 0.0, 0.0, 0.0), 1.0, debug={"x": 1.0})  # debug is not compared
    assert a.body_rate_ff_flu_rad_s == ZERO3 and a.torque_flu_nm == ZERO3
