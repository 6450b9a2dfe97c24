"""The compiled control kernels (companion.control.kernels, geometric_kernels): compiled numba code
rounds exactly as the same functions run as plain Python (CARGO_DQ_NO_JIT=1, in a subprocess), for
every law the factory builds, with and without the integral action; `command_parts` gives the
fields of `update` with the offsets added to the reference; warm_up is idempotent."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO

from companion.control import kernels
from companion.control.base import AcceptsReferenceOffset
from companion.control.estimation import BiasEstimate, EstimationOptions, IntegralController
from companion.control.factory import KINDS, make_controller_set
from companion.control.preview import PreviewController
from companion.control.samples import random_inputs
from companion.model.state import CargoParams, CargoState, Command, Reference

PARAMS = CargoParams()

# run in both processes: every law (pose and load, each kind, with and without integral action,
# with integral action over preview, the geometric nominal feed-forward) over random inputs, in
# sequence (the wrappers carry state)
_SCRIPT = """
import dataclasses, json, sys
import numpy as np
from companion import jit
from companion.control.factory import make_controller_set, set_preview_source
from companion.control.samples import random_inputs
from companion.model.state import CargoParams
P = CargoParams()
opts = [None, {"options": {"estimation": True}}, {"options": {"estimation": {"observer_rad_s": 0.0}}},
        {"options": {"estimation": {"observer_rad_s": 0.0}, "preview": True}}]
out = {"jit": jit.JIT}
for kind in ("dq", "geometric"):
    for i, g in enumerate(opts + ([{"options": {"feedforward": "nominal"}}] if kind == "geometric" else [])):
        cs = make_controller_set(kind, P, g)
        rng = np.random.default_rng(7)
        rows = []
        for k in range(40):
            st, ru, rl = random_inputs(rng, P)
            st = dataclasses.replace(st, t_s=0.01 * k)
            # preview: a plan that is this step's load reference, moving on at its velocity
            set_preview_source(cs, lambda t, r=rl, t0=st.t_s: dataclasses.replace(
                r, t_s=t, pos_enu_m=tuple(p + v * (t - t0) for p, v in zip(r.pos_enu_m, r.vel_enu_m_s))))
            for ctl, ref in ((cs.pose, dataclasses.replace(ru, t_s=st.t_s)),
                             (cs.load, dataclasses.replace(rl, t_s=st.t_s))):
                c = ctl.update(st, ref)
                rows.append([list(c.quat_wxyz), c.thrust_n, list(c.body_rate_ff_flu_rad_s),
                             list(c.torque_flu_nm), sorted(c.debug.items())])
        out[f"{kind}-{i}"] = rows
json.dump(out, sys.stdout)
"""


def _run(no_jit: bool) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k != "CARGO_DQ_NO_JIT"}
    if no_jit:
        env["CARGO_DQ_NO_JIT"] = "1"
    done = subprocess.run([sys.executable, "-c", _SCRIPT], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=240, check=True)
    out: dict[str, object] = json.loads(done.stdout)
    return out


@pytest.mark.skipif(not kernels.JIT, reason="numba not in use (CARGO_DQ_NO_JIT set)")
def test_compiled_laws_round_exactly_as_plain_python() -> None:
    compiled, plain = _run(no_jit=False), _run(no_jit=True)
    assert compiled.pop("jit") is True and plain.pop("jit") is False
    assert compiled.keys() == plain.keys() and len(compiled) == 9
    for key in compiled:
        # JSON keeps every float's 17 significant digits: equal text = equal bits
        assert compiled[key] == plain[key], key
    for kind in ("dq", "geometric"):  # the preview flew its window (the plan agreed)
        assert any(["preview_on", 1.0] in row[4] for row in compiled[f"{kind}-3"])  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("role", ["pose", "load"])
def test_command_parts_are_update_of_the_offset_reference(kind: str, role: str) -> None:
    ctl = getattr(make_controller_set(kind, PARAMS), role)
    assert isinstance(ctl, AcceptsReferenceOffset)
    rng = np.random.default_rng(3)
    for _ in range(20):
        st, ru, rl = random_inputs(rng, PARAMS)
        ref = ru if role == "pose" else rl
        a, j, s = (tuple(float(x) for x in rng.normal(size=3)) for _ in range(3))
        shifted = dataclasses.replace(
            ref,
            acc_enu_m_s2=tuple(x + y for x, y in zip(ref.acc_enu_m_s2, a, strict=True)),
            jerk_enu_m_s3=tuple(x + y for x, y in zip(ref.jerk_enu_m_s3, j, strict=True)),
            snap_enu_m_s4=tuple(x + y for x, y in zip(ref.snap_enu_m_s4, s, strict=True)),
        )
        one = Command(*ctl.command_parts(st, ref, a, j, s))  # type: ignore[arg-type]
        two = ctl.update(st, shifted)
        assert one == two and one.debug == two.debug
        # and the offsets matter (the laws use the acceleration)
        assert ctl.update(st, ref) != one


def test_offset_laws_reject_the_wrong_target() -> None:
    cs = make_controller_set("dq", PARAMS)
    z = (0.0, 0.0, 0.0)
    st, ru, rl = random_inputs(np.random.default_rng(0), PARAMS)
    with pytest.raises(ValueError, match="load reference"):
        cs.load.command_parts(st, ru, z, z, z)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="UAV reference"):
        cs.pose.command_parts(st, Reference(0.0, rl.pos_enu_m, target="load"), z, z, z)  # type: ignore[attr-defined]


_WARM_SCRIPT = """
import dataclasses, json, sys
import numpy as np
from companion.control import geometric_kernels, kernels
from companion.control.factory import make_controller_set, set_preview_source
from companion.control.samples import random_inputs
from companion.model.state import CargoParams
def signatures():
    out = {}
    for mod in (kernels, geometric_kernels):
        for name in mod.__all__:
            fn = getattr(mod, name)
            if hasattr(fn, "signatures"):
                out[name] = sorted(str(s) for s in fn.signatures)
    return out
kernels.warm_up()
warm = signatures()
P = CargoParams()
opts = [None, {"options": {"estimation": True}}, {"options": {"estimation": {"observer_rad_s": 0.0}}},
        {"options": {"estimation": True, "preview": True}}, {"options": {"preview": True}},
        {"options": {"feedforward": "nominal", "estimation": True}}]
z = (0.0, 0.0, 0.0)
for kind in ("dq", "geometric"):
    for g in opts:
        cs = make_controller_set(kind, P, g)
        st, ru, rl = random_inputs(np.random.default_rng(0), P)
        set_preview_source(cs, lambda t, r=rl: dataclasses.replace(r, t_s=t))
        for k in range(3):
            s = dataclasses.replace(st, t_s=0.01 * k)
            cs.pose.update(s, ru)
            cs.load.update(s, rl)
        if g is None:
            cs.pose.command_parts(s, ru, z, z, z)
            cs.load.command_parts(s, rl, z, z, z)
json.dump({"warm": warm, "after": signatures()}, sys.stdout)
"""


@pytest.mark.skipif(not kernels.JIT, reason="numba not in use (CARGO_DQ_NO_JIT set)")
def test_warm_up_compiles_what_a_flight_calls() -> None:
    """In a fresh process: after warm_up, every law through its class (each family, with and
    without integral action and preview) runs on the kernels warm_up compiled, no new ones."""
    done = subprocess.run([sys.executable, "-c", _WARM_SCRIPT], cwd=REPO, capture_output=True, text=True,
                          timeout=240, check=True)
    out = json.loads(done.stdout)
    assert out["after"] == out["warm"]
    assert all(out["warm"][k] for k in ("dq_load_est_k", "geo_load_est_k", "dq_load_k", "geo_pose_flat_k"))


def test_warm_up_is_idempotent() -> None:
    kernels.warm_up()
    kernels.warm_up()  # a second call returns at once; the laws still run
    st, _ru, rl = random_inputs(np.random.default_rng(1), PARAMS)
    assert make_controller_set("dq", PARAMS).load.update(st, rl).thrust_n > 0.0


class _Recorder:
    """A law that records what it is asked to fly."""

    name = "recorder"

    def __init__(self) -> None:
        self.seen: list[tuple[Reference, tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = []

    def reset(self) -> None:
        return None

    def update(self, state: CargoState, ref: Reference) -> Command:
        return Command(*self.command_parts(state, ref, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))  # type: ignore[arg-type]

    def command_parts(self, state, ref, acc_off, jerk_off, snap_off):  # type: ignore[no-untyped-def]
        self.seen.append((ref, acc_off, jerk_off, snap_off))
        return (1.0, 0.0, 0.0, 0.0), 5.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), {}


def test_integral_offsets_reach_a_previewed_law() -> None:
    """Integral action (observer off) over preview: the law flies the smoothed reference AND the
    integral's offsets (they are not dropped by the smoothing)."""
    law = _Recorder()
    pv = PreviewController(law, 0.4)
    ctl = IntegralController(pv, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), PARAMS.m_total_kg, PARAMS.g_m_s2,
                             BiasEstimate(), EstimationOptions(observer_rad_s=0.0), PARAMS.m_v_kg)

    def source(t: float) -> Reference:  # a load reference accelerating along x
        return Reference(t, (0.5 * t * t, 0.0, 1.0), (t, 0.0, 0.0), (1.0, 0.0, 0.0), target="load")

    pv.set_source(source)
    z = (0.0, 0.0, 0.0)
    for k in range(3):  # the integral moves once dt > 0
        t = 1.0 + 0.01 * k
        ref = source(t)
        x = 0.5 * t * t + 0.02
        st = CargoState(t, (x, 0.02, 1.3), z, (1.0, 0.0, 0.0, 0.0), z, (x, 0.02, 1.0), z)
        cmd = ctl.update(st, ref)
        seen_ref, a, j, _s = law.seen[-1]
        assert seen_ref == pv.smoothed(ref) != ref
        assert cmd.debug["preview_on"] == 1.0
    # load 2 cm ahead of x_d and 2 cm off in y: the integral pushes back on both axes
    assert a[0] < 0.0 and a[1] < 0.0 and j[0] < 0.0 and j[1] < 0.0
