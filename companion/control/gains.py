"""Controller gains: the paper's dual-number gains, the project's design rule, and the matching rule
that gives the geometric baseline the same closed-loop natural frequencies and damping.

Pure core, no I/O. See docs/control.md ("Gains").

DQ gains are dual vectors, real part + dual part ε, one number per axis:
  k_pv, k_vv — UAV pose loop: real part on attitude (eq:drone controller, eq:tau_u), dual part on
               the UAV position (slack cable, eq:F_u);
  k_pl, k_vl — load loop: real part on the cable direction, dual part on the load position.
Every pair (k_p, k_v) acts on a loop whose ideal closed-loop error dynamics is ë + k_v ė + k_p e = 0,
so ωn = √k_p and ζ = k_v / (2 √k_p).

Mapping (YAML / Python) form accepted by `parse_dq_gains`:
  {k_pv: {real: [..3], dual: [..3]}, k_vv: {...}, k_pl: {...}, k_vl: {...}}  (a number = all axes)
and by `parse_geometric_gains`: {k_x, k_v, k_q, k_w, k_R, k_Omega, k_x_uav, k_v_uav}, each a number or
3-list, in physical units (N/m, N s/m, N, N s, N m/rad, N m s/rad).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from companion.errors import CargoDqError
from companion.model.state import CargoParams, Vec3

__all__ = [
    "DEFAULT_RULE",
    "INNER_LOOP_BANDWIDTH_RAD_S",
    "TIME_SCALE_SEPARATION",
    "DQGains",
    "DualGain",
    "GainRule",
    "GainsError",
    "GeometricGains",
    "default_gains",
    "design_dq_gains",
    "dq_gains_to_mapping",
    "geometric_gains_to_mapping",
    "loop_frequencies",
    "match_geometric_gains",
    "paper_gains",
    "parse_dq_gains",
    "parse_geometric_gains",
]


class GainsError(CargoDqError, ValueError):
    """A bad gains entry: `field` is a dotted path inside the gains mapping (e.g. `k_pv.dual[2]`)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message, field=field)


@dataclass(frozen=True, slots=True)
class DualGain:
    """A dual-vector gain k = real + dual ε (per axis)."""

    real: Vec3
    dual: Vec3


@dataclass(frozen=True, slots=True)
class DQGains:
    k_pv: DualGain
    k_vv: DualGain
    k_pl: DualGain
    k_vl: DualGain


@dataclass(frozen=True, slots=True)
class GeometricGains:
    """Gains of the Sreenath/Lee geometric controllers, physical units, per axis.

    k_x, k_v: load position loop (N/m, N s/m); k_q, k_w: cable direction (N, N s);
    k_R, k_Omega: attitude (N m/rad, N m s/rad); k_x_uav, k_v_uav: UAV position loop of the
    slack-cable pose controller (N/m, N s/m)."""

    k_x: Vec3
    k_v: Vec3
    k_q: Vec3
    k_w: Vec3
    k_R: Vec3
    k_Omega: Vec3
    k_x_uav: Vec3
    k_v_uav: Vec3


# The measured bandwidth (gain still above −3 dB) of the autopilot's attitude loop
# (sitl_sim.plant.inner_loop defaults, tuned for this vehicle; docs/physics.md "Inner loop", checked by
# tests/test_dq_control.py) and the time-scale separation the rule keeps between each loop and the
# loop inside it.
INNER_LOOP_BANDWIDTH_RAD_S = 15.0
TIME_SCALE_SEPARATION = 3.0
# (15.0 since the inner loop's D term is PX4's, on the derivative of the filtered gyro; 15.5 with
# PX4's rate-loop timing and the D term on the unfiltered samples; 16.5 on the earlier every-1-ms
# loop.) The rule's two derived loops, rounded to 0.1 rad/s: cable 15.0/3 = 5.0, load position
# 5.0/3 ≈ 1.7
_CABLE_WN = round(INNER_LOOP_BANDWIDTH_RAD_S / TIME_SCALE_SEPARATION, 1)
_POS_WN = round(_CABLE_WN / TIME_SCALE_SEPARATION, 1)


@dataclass(frozen=True, slots=True)
class GainRule:
    """Pole placement per loop: natural frequency ωn (rad/s) and damping ζ; k_p = ωn², k_v = 2ζωn.

    The rule (docs/control.md §5, docs/sim1_tuning.md): time-scale separation, each outer loop
    ≥ 3× slower than the loop inside it, starting from the measured bandwidth of the autopilot's
    attitude loop (INNER_LOOP_BANDWIDTH_RAD_S = 15.0 rad/s: gain 0.710 there, −3 dB at ≈ 15.1 rad/s,
    with the tuned PX4-like inner loop, rate P 0.4 / D 0.006, attitude P 12, PX4's 250 Hz rate loop,
    gyro filter and D term; 15.5 with the D term on the unfiltered gyro, 16.5 when the loop ran every
    1 ms on the true rate). The cable
    loop acts through the UAV attitude: ωn = 15.0/3 = 5.0 rad/s, ζ = 0.7 (the inner loop's lag adds
    phase; in a 0.5–1.0 scan 0.6–0.7 gave the lowest max error, at 5.5 rad/s). The load position loop
    (x, y) acts through the cable direction: ωn = 5.0/3 ≈ 1.7 rad/s, ζ = 1; its z acts through the thrust
    magnitude alone
    (motor pole ≈ 40 rad/s) and stays at 4 rad/s. The torque-level attitude law (the paper's own
    path) replaces the inner loop at 25 rad/s, ζ = 0.9 (4.5× the cable loop), and the slack UAV
    position loop, which acts through the attitude directly, stays at 2 rad/s (z 4), inside its
    15.0/3 bound."""

    pos_wn: float = _POS_WN
    pos_zeta: float = 1.0
    cable_wn: float = _CABLE_WN
    cable_zeta: float = 0.7
    att_wn: float = 25.0
    att_zeta: float = 0.9
    uav_pos_wn: float = 2.0
    uav_pos_zeta: float = 1.0
    # the z axis of the position loops acts through the thrust magnitude alone (no attitude or
    # cable lag in the way), so it may be stiffer; None = same as x, y
    pos_wn_z: float | None = 4.0
    uav_pos_wn_z: float | None = 4.0


DEFAULT_RULE = GainRule()


def _v(x: float) -> Vec3:
    return (float(x), float(x), float(x))


def paper_gains() -> DQGains:
    """Table I exactly: k_pv = [10,10,10] + [1,1,4]ε, k_vv = [1,1,1] + [1,1,4]ε,
    k_pl = [2,2,2] + [1,1,4]ε, k_vl = [0.5,0.5,0.5] + [1,1,4]ε."""
    d = (1.0, 1.0, 4.0)
    return DQGains(
        k_pv=DualGain(_v(10.0), d),
        k_vv=DualGain(_v(1.0), d),
        k_pl=DualGain(_v(2.0), d),
        k_vl=DualGain(_v(0.5), d),
    )


def design_dq_gains(rule: GainRule = DEFAULT_RULE) -> DQGains:
    """k_p = ωn², k_v = 2 ζ ωn for each loop (same on every axis, except the position loops' z when
    the rule gives pos_wn_z / uav_pos_wn_z)."""

    def pd(wn: float, zeta: float, wn_z: float | None = None) -> tuple[Vec3, Vec3]:
        wz = wn if wn_z is None else wn_z
        return (wn * wn, wn * wn, wz * wz), (2.0 * zeta * wn, 2.0 * zeta * wn, 2.0 * zeta * wz)

    att_p, att_d = pd(rule.att_wn, rule.att_zeta)
    uav_p, uav_d = pd(rule.uav_pos_wn, rule.uav_pos_zeta, rule.uav_pos_wn_z)
    cab_p, cab_d = pd(rule.cable_wn, rule.cable_zeta)
    pos_p, pos_d = pd(rule.pos_wn, rule.pos_zeta, rule.pos_wn_z)
    return DQGains(
        k_pv=DualGain(att_p, uav_p),
        k_vv=DualGain(att_d, uav_d),
        k_pl=DualGain(cab_p, pos_p),
        k_vl=DualGain(cab_d, pos_d),
    )


def match_geometric_gains(dq: DQGains, params: CargoParams) -> GeometricGains:
    """The geometric gains that give the same linearised closed loop, axis by axis.

    The geometric laws are written as forces/torques, the DQ laws as accelerations, so each gain is
    the DQ gain times the inertia the loop moves: load position m = m_v + m_l (A = −k_x e_x − k_v e_v
    + m(ẍ_d + g e3) ⇒ ë = −(k_x/m) e − (k_v/m) ė); cable direction m_v l (m_v l q̈_c = F_⊥); attitude
    J (J ω̇ = M, e_R ≈ θ for small errors); UAV position m_v."""
    m = params.m_total_kg
    mvl = params.m_v_kg * params.cable_length_m
    j = params.inertia_diag_kg_m2

    def s(k: float, v: Vec3) -> Vec3:
        return (k * v[0], k * v[1], k * v[2])

    def jm(v: Vec3) -> Vec3:
        return (j[0] * v[0], j[1] * v[1], j[2] * v[2])

    return GeometricGains(
        k_x=s(m, dq.k_pl.dual),
        k_v=s(m, dq.k_vl.dual),
        k_q=s(mvl, dq.k_pl.real),
        k_w=s(mvl, dq.k_vl.real),
        k_R=jm(dq.k_pv.real),
        k_Omega=jm(dq.k_vv.real),
        k_x_uav=s(params.m_v_kg, dq.k_pv.dual),
        k_v_uav=s(params.m_v_kg, dq.k_vv.dual),
    )


def default_gains(kind: str, params: CargoParams | None = None) -> DQGains | GeometricGains:
    """Project defaults: `design_dq_gains(DEFAULT_RULE)` for "dq", and its match for "geometric"."""
    dq = design_dq_gains(DEFAULT_RULE)
    if kind == "dq":
        return dq
    if kind == "geometric":
        return match_geometric_gains(dq, params if params is not None else CargoParams())
    raise GainsError("kind", f"unknown controller kind {kind!r} (expected 'dq' or 'geometric')")


def loop_frequencies(dq: DQGains) -> dict[str, tuple[Vec3, Vec3]]:
    """(ωn, ζ) per axis of each loop of a DQ gain set (ωn = √k_p, ζ = k_v / 2√k_p)."""

    def wz(kp: Vec3, kv: Vec3) -> tuple[Vec3, Vec3]:
        wn = tuple(math.sqrt(k) for k in kp)
        zeta = tuple(kv[i] / (2.0 * wn[i]) for i in range(3))
        return wn, zeta  # type: ignore[return-value]

    return {
        "attitude": wz(dq.k_pv.real, dq.k_vv.real),
        "uav_position": wz(dq.k_pv.dual, dq.k_vv.dual),
        "cable_direction": wz(dq.k_pl.real, dq.k_vl.real),
        "load_position": wz(dq.k_pl.dual, dq.k_vl.dual),
    }


# --- parsing ---------------------------------------------------------------------------------------


def _vec3(value: Any, field: str) -> Vec3:
    if isinstance(value, bool):
        raise GainsError(field, f"expected a number or a list of 3 numbers, got {value!r}")
    if isinstance(value, int | float):
        items = [value, value, value]
    elif isinstance(value, list | tuple):
        if len(value) != 3:
            raise GainsError(field, f"expected 3 numbers (x, y, z), got {len(value)}")
        items = list(value)
    else:
        raise GainsError(field, f"expected a number or a list of 3 numbers, got {type(value).__name__}")
    out = []
    for i, x in enumerate(items):
        f = field if not isinstance(value, list | tuple) else f"{field}[{i}]"
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise GainsError(f, f"expected a number, got {x!r}")
        xf = float(x)
        if not math.isfinite(xf):
            raise GainsError(f, f"must be finite, got {x!r}")
        if xf <= 0.0:
            raise GainsError(f, f"must be > 0, got {x!r}")
        out.append(xf)
    return (out[0], out[1], out[2])


def _check_keys(gains: Mapping[str, Any], expected: tuple[str, ...], prefix: str) -> None:
    if not isinstance(gains, Mapping):
        raise GainsError(prefix or "gains", f"expected a mapping, got {type(gains).__name__}")
    for key in gains:
        if key not in expected:
            name = f"{prefix}.{key}" if prefix else str(key)
            raise GainsError(name, f"unknown gain (expected one of {', '.join(expected)})")
    for key in expected:
        if key not in gains:
            name = f"{prefix}.{key}" if prefix else key
            raise GainsError(name, "missing")


DQ_KEYS = ("k_pv", "k_vv", "k_pl", "k_vl")
GEOMETRIC_KEYS = ("k_x", "k_v", "k_q", "k_w", "k_R", "k_Omega", "k_x_uav", "k_v_uav")


def parse_dq_gains(gains: Mapping[str, Any]) -> DQGains:
    """Validate a DQ gains mapping; unknown, missing, non-numeric, non-finite or ≤ 0 entries raise
    GainsError naming the entry."""
    _check_keys(gains, DQ_KEYS, "")
    parts = {}
    for key in DQ_KEYS:
        entry = gains[key]
        _check_keys(entry, ("real", "dual"), key)
        parts[key] = DualGain(_vec3(entry["real"], f"{key}.real"), _vec3(entry["dual"], f"{key}.dual"))
    return DQGains(**parts)


def parse_geometric_gains(gains: Mapping[str, Any]) -> GeometricGains:
    """Validate a geometric gains mapping (all of GEOMETRIC_KEYS, physical units)."""
    _check_keys(gains, GEOMETRIC_KEYS, "")
    return GeometricGains(**{k: _vec3(gains[k], k) for k in GEOMETRIC_KEYS})


def dq_gains_to_mapping(g: DQGains) -> dict[str, dict[str, list[float]]]:
    return {
        k: {"real": list(getattr(g, k).real), "dual": list(getattr(g, k).dual)} for k in DQ_KEYS
    }


def geometric_gains_to_mapping(g: GeometricGains) -> dict[str, list[float]]:
    return {k: list(getattr(g, k)) for k in GEOMETRIC_KEYS}
