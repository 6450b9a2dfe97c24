"""Random but realistic controller inputs: a taut-cable state (load hanging within a few tens of
degrees of the vertical, moving, the UAV tilted and turning) with a UAV and a load reference near
it. Shared by the controller contract tests and benchmarks/bench_control.py, so both exercise the
laws on the same kind of input. Pure core (numpy for the draws only)."""

from __future__ import annotations

import math

import numpy as np

from companion.algebra.quaternion import Quaternion
from companion.model.state import CargoParams, CargoState, Reference

__all__ = ["random_inputs"]


def _v(a: np.ndarray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def random_inputs(rng: np.random.Generator, params: CargoParams) -> tuple[CargoState, Reference, Reference]:
    """(state, UAV reference, load reference): load ~2 m up, cable direction e3 + N(0, 0.3²) per
    axis, its rate N(0, 0.5²) across the cable, load velocity N(0, 0.5²), UAV attitude a rotation
    of up to 0.6 rad about a random axis, body rate N(0, 0.5²), time U(0, 10) s; the references
    0.2 m (sd) off the UAV or load with velocity, acceleration 0.5 and jerk, snap 1 (sd), any
    yaw and a yaw rate N(0, 0.3²)."""
    l = params.cable_length_m
    tl = rng.normal(size=3) + np.array([0, 0, 2.0])
    q = rng.normal(size=3) * 0.3 + np.array([0, 0, 1.0])
    q /= np.linalg.norm(q)
    dq = rng.normal(size=3) * 0.5
    dq -= (dq @ q) * q
    vl = rng.normal(size=3) * 0.5
    axis = rng.normal(size=3)
    att = Quaternion.from_axis_angle(_v(axis / np.linalg.norm(axis)), float(rng.uniform(0, 0.6)))
    st = CargoState(
        float(rng.uniform(0, 10)), _v(tl + l * q), _v(vl + l * dq), att.as_tuple(),
        _v(rng.normal(size=3) * 0.5), _v(tl), _v(vl),
    )

    def ref(target: str, base: np.ndarray) -> Reference:
        return Reference(
            st.t_s, _v(base + rng.normal(size=3) * 0.2), _v(rng.normal(size=3) * 0.5),
            _v(rng.normal(size=3) * 0.5), _v(rng.normal(size=3)), _v(rng.normal(size=3)),
            yaw_rad=float(rng.uniform(-math.pi, math.pi)), yaw_rate_rad_s=float(rng.normal() * 0.3),
            target=target,
        )

    return st, ref("uav", np.array(st.uav_pos_enu_m)), ref("load", tl)
