"""The one typed loader for mission YAML (`config/missions/*.yaml`), used by `companion simulate`,
`companion montecarlo` and `companion fly`.

`load_mission(path) -> Mission` composes the YAML node tree (keeping every node's line), walks
it section by section, rejects unknown keys, wrong types and out-of-range values, and raises
`MissionError` whose `str()` is one line `file:line: field.path: what is wrong`. Everything has
a default; precedence is defaults → file → command line (`apply_overrides`). The schema is
documented in docs/missions.md.

Pure core: the only I/O is reading the mission file and the vehicle file it names. No printing.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import SafeConstructor

from companion.control import gains as gains_mod
from companion.control.factory import GainsError, make_controller_set
from companion.flight.trajectories import TRAJECTORY_TYPES, TrajectoryError, make_trajectory
from companion.link.url import UrlError, parse_url
from companion.mission.schema import (
    ACTIONS,
    ATTITUDE_PATHS,
    BACKENDS,
    CONTROLLER_TYPES,
    DISTURBANCE_MODELS,
    PERTURBED,
    RAISE_PROFILES,
    SETUP_PROFILES,
    ControllerConfig,
    Disturbance,
    Failsafes,
    Geofence,
    LandPhase,
    Limits,
    LinkConfig,
    LowerPhase,
    Mission,
    MissionError,
    MonteCarloConfig,
    Phases,
    PullPhase,
    RaisePhase,
    SetDownPhase,
    SetupPhase,
    SimConfig,
    TimedPhase,
    TrackPhase,
)
from companion.model.state import CargoParams, Vec3
from sitl_sim.plant.scenario import Scenario

__all__ = [
    "ControllerConfig",
    "Failsafes",
    "LandPhase",
    "Limits",
    "LinkConfig",
    "LowerPhase",
    "Mission",
    "MissionError",
    "MonteCarloConfig",
    "Phases",
    "PullPhase",
    "RaisePhase",
    "Scenario",
    "SetDownPhase",
    "SetupPhase",
    "SimConfig",
    "TimedPhase",
    "TrackPhase",
    "apply_overrides",
    "load_mission",
    "mission_from_text",
]


_NUM_RE = re.compile(r"^[-+]?(\d[\d_]*)?\.?\d*([eE][-+]?\d+)?$")


class _Ctx:
    def __init__(self, file: str) -> None:
        self.file = file
        self.constructor = SafeConstructor()

    def error(self, node: yaml.Node | None, field: str, message: str) -> MissionError:
        line = node.start_mark.line + 1 if node is not None else None
        return MissionError(self.file, line, field, message)

    def value(self, node: yaml.Node, field: str = "<yaml>") -> Any:
        try:
            return self.constructor.construct_object(node, deep=True)
        except yaml.YAMLError as exc:  # e.g. an unknown !!tag
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise self.error(node, field, f"cannot read this value: {problem}") from None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


class _Map:
    """A mapping node: checks keys against `allowed`, reads typed values with their lines."""

    def __init__(self, ctx: _Ctx, node: yaml.Node, path: str, allowed: tuple[str, ...] | frozenset[str]):
        self.ctx, self.node, self.path = ctx, node, path
        if not isinstance(node, yaml.MappingNode):
            raise ctx.error(node, path or "<top>", f"expected a mapping, got {_kind(ctx, node)}")
        self.items: dict[str, tuple[yaml.Node, yaml.Node]] = {}
        for k, v in node.value:
            if not isinstance(k, yaml.ScalarNode):
                raise ctx.error(k, path or "<top>", "keys must be plain names")
            key = str(k.value)
            if key in self.items:
                first = self.items[key][0].start_mark.line + 1
                raise ctx.error(k, _join(path, key), f"duplicate key (first given on line {first})")
            if key not in allowed:
                raise ctx.error(
                    k, _join(path, key), f"unknown key (allowed here: {', '.join(sorted(allowed))})"
                )
            self.items[key] = (k, v)

    def __contains__(self, key: str) -> bool:
        return key in self.items

    def key_node(self, key: str) -> yaml.Node:
        return self.items[key][0] if key in self.items else self.node

    def raw(self, key: str) -> yaml.Node | None:
        return self.items[key][1] if key in self.items else None

    def f(self, key: str) -> str:
        return _join(self.path, key)

    def num(
        self,
        key: str,
        default: float | None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        nullable: bool = False,
    ) -> Any:
        n = self.raw(key)
        if n is None:
            return default
        if nullable and n.tag == "tag:yaml.org,2002:null":
            return None
        x = _as_number(self.ctx, n, self.f(key))
        _check_range(self.ctx, n, self.f(key), x, lo, hi, lo_open)
        return x

    def integer(self, key: str, default: int, lo: int, hi: int) -> int:
        n = self.raw(key)
        if n is None:
            return default
        v = self.ctx.value(n, self.f(key))
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.ctx.error(n, self.f(key), f"expected an integer, got {_show(n)}")
        if not lo <= v <= hi:
            raise self.ctx.error(n, self.f(key), f"{v} is out of range ({lo}..{hi})")
        return v

    def vec3(self, key: str, default: Vec3 | None, *, nullable: bool = False) -> Any:
        n = self.raw(key)
        if n is None:
            return default
        if nullable and n.tag == "tag:yaml.org,2002:null":
            return None
        return _as_vec3(self.ctx, n, self.f(key))

    def boolean(self, key: str, default: bool) -> bool:
        n = self.raw(key)
        if n is None:
            return default
        v = self.ctx.value(n, self.f(key))
        if not isinstance(v, bool):
            raise self.ctx.error(n, self.f(key), f"expected true or false, got {_show(n)}")
        return v

    def string(
        self, key: str, default: str | None, *, choices: tuple[str, ...] | None = None, nullable: bool = False
    ) -> Any:
        n = self.raw(key)
        if n is None:
            return default
        if nullable and n.tag == "tag:yaml.org,2002:null":
            return None
        if not isinstance(n, yaml.ScalarNode) or n.tag != "tag:yaml.org,2002:str" or not n.value:
            raise self.ctx.error(n, self.f(key), f"expected a non-empty string, got {_show(n)}")
        if choices is not None and n.value not in choices:
            raise self.ctx.error(n, self.f(key), f"must be one of {', '.join(choices)}, got {n.value!r}")
        return str(n.value)

    def sub(self, key: str, allowed: tuple[str, ...] | frozenset[str]) -> _Map | None:
        n = self.raw(key)
        if n is None or n.tag == "tag:yaml.org,2002:null":
            return None
        return _Map(self.ctx, n, self.f(key), allowed)


def _kind(ctx: _Ctx, node: yaml.Node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return _show(node)


def _show(node: yaml.Node) -> str:
    if isinstance(node, yaml.ScalarNode):
        if node.tag == "tag:yaml.org,2002:null":
            return "null"
        return repr(node.value) if node.tag == "tag:yaml.org,2002:str" else str(node.value)
    return "a mapping" if isinstance(node, yaml.MappingNode) else "a list"


def _as_number(ctx: _Ctx, n: yaml.Node, field: str) -> float:
    if not isinstance(n, yaml.ScalarNode) or n.tag not in (
        "tag:yaml.org,2002:int",
        "tag:yaml.org,2002:float",
    ):
        hint = (
            " (quoted?)" if isinstance(n, yaml.ScalarNode) and _NUM_RE.match(str(n.value)) and n.value else ""
        )
        raise ctx.error(n, field, f"expected a number, got {_show(n)}{hint}")
    x = float(ctx.value(n, field))
    if not math.isfinite(x):
        raise ctx.error(n, field, f"must be finite, got {n.value}")
    return x


def _check_range(
    ctx: _Ctx, n: yaml.Node, field: str, x: float, lo: float | None, hi: float | None, lo_open: bool
) -> None:
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise ctx.error(n, field, f"{x:g} is out of range (must be {'>' if lo_open else '>='} {lo:g})")
    if hi is not None and x > hi:
        raise ctx.error(n, field, f"{x:g} is out of range (must be <= {hi:g})")


def _as_vec3(ctx: _Ctx, n: yaml.Node, field: str) -> Vec3:
    if not isinstance(n, yaml.SequenceNode) or len(n.value) != 3:
        got = f"{len(n.value)} items" if isinstance(n, yaml.SequenceNode) else _show(n)
        raise ctx.error(n, field, f"expected a list of 3 numbers [x, y, z], got {got}")
    x, y, z = (_as_number(ctx, item, f"{field}[{i}]") for i, item in enumerate(n.value))
    return (x, y, z)


def _node_at(node: yaml.Node, parts: list[str | int]) -> yaml.Node:
    """The deepest node along `parts` (keys / indices) that exists."""
    cur = node
    for p in parts:
        nxt = None
        if isinstance(cur, yaml.MappingNode) and isinstance(p, str):
            for k, v in cur.value:
                if isinstance(k, yaml.ScalarNode) and k.value == p:
                    nxt = v
                    break
        elif isinstance(cur, yaml.SequenceNode) and isinstance(p, int) and 0 <= p < len(cur.value):
            nxt = cur.value[p]
        if nxt is None:
            return cur
        cur = nxt
    return cur


def _split_field(f: str) -> list[str | int]:
    out: list[str | int] = []
    for m in re.finditer(r"([^.\[\]]+)|\[(\d+)\]", f):
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
    return out


# ---------------------------------------------------------------------------------------------
# Sections

_TOP = (
    "name",
    "vehicle",
    "controller",
    "phases",
    "limits",
    "failsafes",
    "link",
    "scenario",
    "sim",
    "montecarlo",
)


def _vehicle(ctx: _Ctx, top: _Map, mission_dir: Path) -> Any:
    from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, ParamsError, load_vehicle, vehicle_from_mapping

    n = top.raw("vehicle")
    try:
        if n is None or n.tag == "tag:yaml.org,2002:null":
            return load_vehicle(DEFAULT_VEHICLE_PATH)
        if isinstance(n, yaml.ScalarNode) and n.tag == "tag:yaml.org,2002:str":
            path = (mission_dir / n.value).resolve()
            if not path.is_file():
                raise ctx.error(n, "vehicle", f"no such vehicle file {n.value!r} (looked for {path})")
            return load_vehicle(path)
        if not isinstance(n, yaml.MappingNode):
            raise ctx.error(n, "vehicle", f"expected a file path or a mapping, got {_kind(ctx, n)}")
        # inline mapping; `file:` gives a base whose values the other keys override
        data: dict[str, Any] = {}
        lines: dict[str, int] = {}
        for k, v in n.value:
            if not isinstance(k, yaml.ScalarNode):
                raise ctx.error(k, "vehicle", "keys must be plain names")
            if k.value in data or (k.value == "file" and "file" in lines):
                raise ctx.error(k, f"vehicle.{k.value}", "duplicate key")
            lines[str(k.value)] = k.start_mark.line + 1
            data[str(k.value)] = ctx.value(v, f"vehicle.{k.value}")
        base: dict[str, Any] = {}
        if "file" in data:
            fnode = _node_at(n, ["file"])
            if not isinstance(data["file"], str) or not data["file"]:
                raise ctx.error(fnode, "vehicle.file", "expected a path to a vehicle YAML file")
            path = (mission_dir / data.pop("file")).resolve()
            if not path.is_file():
                raise ctx.error(fnode, "vehicle.file", f"no such vehicle file (looked for {path})")
            bv = load_vehicle(path)
            base = {f.name: getattr(bv, f.name) for f in dataclasses.fields(bv)}
            base = {k: list(v) if isinstance(v, tuple) else v for k, v in base.items()}
        base.update(data)
        return vehicle_from_mapping(base, ctx.file, lines)
    except ParamsError as exc:
        if exc.source == ctx.file:
            # inline: the field lives under `vehicle.`
            line = exc.line if exc.line is not None else (n.start_mark.line + 1 if n is not None else None)
            raise MissionError(ctx.file, line, f"vehicle.{exc.field}", exc.message) from None
        raise MissionError(
            exc.source, exc.line, exc.field, f"{exc.message} (vehicle file of {ctx.file})"
        ) from None


def cargo_params_from_vehicle(v: Any) -> CargoParams:
    """The controllers' nominal CargoParams of a vehicle (sitl_sim.plant.params.VehicleParams or alike)."""
    return CargoParams(
        m_v_kg=v.m_v_kg,
        m_l_kg=v.m_l_kg,
        cable_length_m=v.cable_length_m,
        inertia_diag_kg_m2=tuple(v.inertia_diag_kg_m2),
        g_m_s2=v.g_m_s2,
    )


def _validate_gains(
    ctx: _Ctx, kind: str, gains: dict[str, Any], node: yaml.Node, field: str, params: CargoParams
) -> None:
    """Check a complete gains mapping with the controller factory; errors name the gain's line."""
    try:
        make_controller_set(kind, params, gains)
    except GainsError as exc:
        at = _node_at(node, _split_field(exc.field)) if exc.field else node
        raise ctx.error(at, _join(field, exc.field) if exc.field else field, exc.message) from None


def _controller(ctx: _Ctx, top: _Map, params: CargoParams) -> ControllerConfig:
    m = top.sub("controller", ("type", "gains", "dq", "geometric"))
    kind = "dq"
    given: dict[str, tuple[dict[str, Any], yaml.Node, str]] = {}
    if m is not None:
        kind = m.string("type", "dq", choices=CONTROLLER_TYPES)
        if "gains" in m and kind in m:
            raise ctx.error(
                m.key_node("gains"),
                "controller.gains",
                f"give the {kind} gains either as controller.gains or controller.{kind}, not both",
            )
        for key, k in (("gains", kind), ("dq", "dq"), ("geometric", "geometric")):
            n = m.raw(key)
            if n is None or n.tag == "tag:yaml.org,2002:null":
                continue
            if not isinstance(n, yaml.MappingNode):
                raise ctx.error(n, f"controller.{key}", f"expected a mapping of gains, got {_kind(ctx, n)}")
            given[k] = (ctx.value(n, f"controller.{key}"), n, f"controller.{key}")
    resolved: dict[str, dict[str, Any]] = {}
    for k in CONTROLLER_TYPES:
        base: dict[str, Any]
        if k == "dq":
            dq_default = gains_mod.default_gains("dq", params)
            assert isinstance(dq_default, gains_mod.DQGains)
            base = gains_mod.dq_gains_to_mapping(dq_default)
        else:
            # geometric gains not in the file: matched to the DQ gains (the fair-comparison rule)
            base = gains_mod.geometric_gains_to_mapping(
                gains_mod.match_geometric_gains(gains_mod.parse_dq_gains(resolved["dq"]), params)
            )
        if k in given:
            data, node, field = given[k]
            # unknown names are reported before merging (a typo must not silently keep a default)
            merged = {**base, **data} if set(data) <= set(base) else data
            _validate_gains(ctx, k, merged, node, field, params)
            resolved[k] = merged
        else:
            resolved[k] = base
    return ControllerConfig(kind, resolved["dq"], resolved["geometric"])


def _positive(m: _Map, key: str, default: float | None, **kw: Any) -> Any:
    return m.num(key, default, lo=0.0, lo_open=True, **kw)


def _nonneg(m: _Map, key: str, default: float | None, **kw: Any) -> Any:
    return m.num(key, default, lo=0.0, **kw)


def _phases(ctx: _Ctx, top: _Map, params: CargoParams) -> tuple[Phases, yaml.Node | None]:
    l = params.cable_length_m
    allowed = ("setup", "pull", "raise", "track", "hold", "lower", "set_down", "release", "land")
    m = top.sub("phases", allowed)
    if m is None:
        return Phases(raise_=RaisePhase(height_m=3.0 * l)), None
    d = SetupPhase()
    s = m.sub(
        "setup",
        (
            "target_enu_m",
            "yaw_deg",
            "profile",
            "duration_s",
            "pos_tol_m",
            "vel_tol_m_s",
            "att_tol_deg",
            "rate_tol_rad_s",
            "cable_tol_m",
            "dwell_s",
            "timeout_s",
            "cable_tol_rel",
            "swing_tol_deg",
            "noise_k",
            "window_s",
            "pos_tol_max_m",
            "vel_tol_max_m_s",
            "retargets",
        ),
    )
    setup = (
        d
        if s is None
        else SetupPhase(
            target_enu_m=s.vec3("target_enu_m", None, nullable=True),
            yaw_deg=s.num("yaw_deg", None, lo=-360.0, hi=360.0, nullable=True),
            profile=s.string("profile", d.profile, choices=SETUP_PROFILES),
            duration_s=_positive(s, "duration_s", d.duration_s, hi=600.0),
            pos_tol_m=_positive(s, "pos_tol_m", d.pos_tol_m, hi=l),
            vel_tol_m_s=_positive(s, "vel_tol_m_s", d.vel_tol_m_s, hi=10.0),
            att_tol_deg=_positive(s, "att_tol_deg", d.att_tol_deg, hi=90.0),
            rate_tol_rad_s=_positive(s, "rate_tol_rad_s", d.rate_tol_rad_s, hi=100.0),
            cable_tol_m=_positive(s, "cable_tol_m", d.cable_tol_m, hi=0.5 * l),
            dwell_s=_nonneg(s, "dwell_s", d.dwell_s, hi=60.0),
            timeout_s=_positive(s, "timeout_s", d.timeout_s, hi=3600.0),
            cable_tol_rel=_nonneg(s, "cable_tol_rel", d.cable_tol_rel, hi=0.5),
            swing_tol_deg=_positive(s, "swing_tol_deg", d.swing_tol_deg, hi=90.0),
            noise_k=_nonneg(s, "noise_k", d.noise_k, hi=10.0),
            window_s=_positive(s, "window_s", d.window_s, hi=60.0),
            pos_tol_max_m=_positive(s, "pos_tol_max_m", None, hi=l, nullable=True),
            vel_tol_max_m_s=_positive(s, "vel_tol_max_m_s", None, hi=10.0, nullable=True),
            retargets=s.integer("retargets", d.retargets, 0, 20),
        )
    )
    if setup.pos_tol_max_m is not None and setup.pos_tol_max_m < setup.pos_tol_m:
        raise ctx.error(
            s.key_node("pos_tol_max_m") if s is not None else m.node,
            "phases.setup.pos_tol_max_m",
            f"must be at least pos_tol_m ({setup.pos_tol_m:g} m)",
        )
    if setup.vel_tol_max_m_s is not None and setup.vel_tol_max_m_s < setup.vel_tol_m_s:
        raise ctx.error(
            s.key_node("vel_tol_max_m_s") if s is not None else m.node,
            "phases.setup.vel_tol_max_m_s",
            f"must be at least vel_tol_m_s ({setup.vel_tol_m_s:g} m/s)",
        )
    dp = PullPhase()
    p = m.sub("pull", ("thrust_ratio", "cable_tol_m", "liftoff_m", "dwell_s", "timeout_s", "retries"))
    pull = (
        dp
        if p is None
        else PullPhase(
            thrust_ratio=_positive(p, "thrust_ratio", dp.thrust_ratio, hi=3.0),
            cable_tol_m=_positive(p, "cable_tol_m", dp.cable_tol_m, hi=0.5 * l),
            liftoff_m=_positive(p, "liftoff_m", dp.liftoff_m, hi=1.0),
            dwell_s=_nonneg(p, "dwell_s", dp.dwell_s, hi=60.0),
            timeout_s=_positive(p, "timeout_s", dp.timeout_s, hi=3600.0),
            retries=p.integer("retries", dp.retries, 0, 20),
        )
    )
    dr = RaisePhase(height_m=3.0 * l)
    r = m.sub(
        "raise",
        (
            "height_m",
            "profile",
            "duration_s",
            "v_peak_m_s",
            "liftoff_m",
            "liftoff_timeout_s",
            "settle_tol_m",
            "dwell_s",
            "timeout_s",
        ),
    )
    raise_ = (
        dr
        if r is None
        else RaisePhase(
            height_m=_positive(r, "height_m", dr.height_m, hi=100.0),
            profile=r.string("profile", dr.profile, choices=RAISE_PROFILES),
            duration_s=_positive(r, "duration_s", dr.duration_s, hi=600.0),
            v_peak_m_s=_positive(r, "v_peak_m_s", dr.v_peak_m_s, hi=10.0),
            liftoff_m=_positive(r, "liftoff_m", dr.liftoff_m, hi=1.0),
            liftoff_timeout_s=_positive(r, "liftoff_timeout_s", dr.liftoff_timeout_s, hi=600.0),
            settle_tol_m=_positive(r, "settle_tol_m", dr.settle_tol_m, nullable=True, hi=10.0),
            dwell_s=_nonneg(r, "dwell_s", dr.dwell_s, hi=60.0),
            timeout_s=_positive(r, "timeout_s", dr.timeout_s, hi=3600.0),
        )
    )
    if r is not None and "height_m" in r and raise_.profile == "literal":
        raise ctx.error(
            r.key_node("height_m"),
            "phases.raise.height_m",
            "the literal profile climbs 2·v_peak_m_s·duration_s/π; give v_peak_m_s instead",
        )
    if r is not None and "v_peak_m_s" in r and raise_.profile == "cosine":
        raise ctx.error(
            r.key_node("v_peak_m_s"),
            "phases.raise.v_peak_m_s",
            "only for profile: literal (the cosine profile is set by height_m)",
        )
    track = _track(ctx, m, params)
    dh = TimedPhase()
    h = m.sub("hold", ("duration_s",))
    hold = (
        dh
        if h is None
        else TimedPhase(
            _nonneg(h, "duration_s", dh.duration_s, hi=3600.0),
        )
    )
    delivery_keys = [k for k in ("set_down", "release", "land") if k in m]
    lo = m.sub("lower", ("height_m", "speed_m_s", "settle_tol_m", "dwell_s", "timeout_s"))
    if lo is None and "lower" not in m and delivery_keys:
        k = delivery_keys[0]
        raise ctx.error(
            m.key_node(k),
            f"phases.{k}",
            "the delivery cycle needs phases.lower (use lower: {} for its defaults)",
        )
    lower = None
    if "lower" in m:
        dl = LowerPhase()
        lower = (
            dl
            if lo is None
            else LowerPhase(
                height_m=_nonneg(lo, "height_m", dl.height_m, hi=10.0),
                speed_m_s=_positive(lo, "speed_m_s", dl.speed_m_s, hi=10.0),
                settle_tol_m=_positive(lo, "settle_tol_m", dl.settle_tol_m, nullable=True, hi=10.0),
                dwell_s=_nonneg(lo, "dwell_s", dl.dwell_s, hi=60.0),
                timeout_s=_positive(lo, "timeout_s", dl.timeout_s, hi=3600.0),
            )
        )
    ds = SetDownPhase()
    sd = m.sub(
        "set_down",
        ("speed_m_s", "slack_m", "cable_tol_m", "ground_tol_m", "vel_tol_m_s", "dwell_s", "timeout_s"),
    )
    set_down = (
        ds
        if sd is None
        else SetDownPhase(
            speed_m_s=_positive(sd, "speed_m_s", ds.speed_m_s, hi=5.0),
            slack_m=_positive(sd, "slack_m", ds.slack_m, hi=l),
            cable_tol_m=_positive(sd, "cable_tol_m", ds.cable_tol_m, hi=l),
            ground_tol_m=_positive(sd, "ground_tol_m", ds.ground_tol_m, hi=10.0),
            vel_tol_m_s=_positive(sd, "vel_tol_m_s", ds.vel_tol_m_s, hi=10.0),
            dwell_s=_nonneg(sd, "dwell_s", ds.dwell_s, hi=60.0),
            timeout_s=_positive(sd, "timeout_s", ds.timeout_s, hi=3600.0),
        )
    )
    if set_down.cable_tol_m >= set_down.slack_m:
        at = (
            sd.key_node("cable_tol_m")
            if sd is not None and "cable_tol_m" in sd
            else (sd.key_node("slack_m") if sd is not None else m.node)
        )
        raise ctx.error(
            at,
            "phases.set_down.cable_tol_m",
            f"must be smaller than slack_m ({set_down.slack_m:g} m) or the cable never reads slack",
        )
    drl = TimedPhase(duration_s=1.0)
    rl = m.sub("release", ("duration_s",))
    release = (
        drl
        if rl is None
        else TimedPhase(
            _nonneg(rl, "duration_s", drl.duration_s, hi=600.0),
        )
    )
    dd = LandPhase()
    la = m.sub(
        "land",
        (
            "offset_enu_m",
            "speed_m_s",
            "touchdown_z_m",
            "touchdown_tol_m",
            "vel_tol_m_s",
            "dwell_s",
            "timeout_s",
        ),
    )
    land = (
        dd
        if la is None
        else LandPhase(
            offset_enu_m=la.vec3("offset_enu_m", None, nullable=True),
            speed_m_s=_positive(la, "speed_m_s", dd.speed_m_s, hi=5.0),
            touchdown_z_m=la.num("touchdown_z_m", None, nullable=True, lo=-1000.0, hi=1000.0),
            touchdown_tol_m=_positive(la, "touchdown_tol_m", dd.touchdown_tol_m, hi=1.0),
            vel_tol_m_s=_positive(la, "vel_tol_m_s", dd.vel_tol_m_s, hi=10.0),
            dwell_s=_nonneg(la, "dwell_s", dd.dwell_s, hi=60.0),
            timeout_s=_positive(la, "timeout_s", dd.timeout_s, hi=3600.0),
        )
    )
    return Phases(setup, pull, raise_, track, hold, lower, set_down, release, land), m.node


def _track(ctx: _Ctx, phases: _Map, params: CargoParams) -> TrackPhase:
    d = TrackPhase()
    t = phases.sub("track", ("trajectory", "settle_tol_m", "dwell_s", "timeout_s"))
    if t is None:
        return d
    kind, tparams = d.trajectory, dict(d.params)
    tr = t.sub("trajectory", ("type", "params"))
    if tr is not None:
        if "type" not in tr:
            raise ctx.error(
                t.key_node("trajectory"),
                "phases.track.trajectory.type",
                f"missing (one of {', '.join(sorted(TRAJECTORY_TYPES))})",
            )
        kind = tr.string("type", None, choices=tuple(sorted(TRAJECTORY_TYPES)))
        pn = tr.raw("params")
        tparams = {}
        if pn is not None and pn.tag != "tag:yaml.org,2002:null":
            pm = _Map(ctx, pn, "phases.track.trajectory.params", TRAJECTORY_TYPES[kind])
            tparams = {
                k: ctx.value(v, f"phases.track.trajectory.params.{k}") for k, (_, v) in pm.items.items()
            }
            # build it once from a nominal start to check every parameter now, with its line
            try:
                make_trajectory(kind, tparams, (0.0, 0.0, 1.0))
            except TrajectoryError as exc:
                parts = _split_field(exc.field or "")
                at = _node_at(pn, parts)
                raise ctx.error(at, f"phases.track.trajectory.params.{exc.field}", exc.message) from None
    return TrackPhase(
        trajectory=kind,
        params=tparams,
        settle_tol_m=_positive(t, "settle_tol_m", d.settle_tol_m, nullable=True, hi=10.0),
        dwell_s=_nonneg(t, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=_positive(t, "timeout_s", d.timeout_s, hi=36000.0),
    )


def _limits(ctx: _Ctx, top: _Map) -> Limits:
    d = Limits()
    m = top.sub("limits", ("tilt_max_deg", "swing_max_deg", "speed_max_m_s", "geofence"))
    if m is None:
        return d
    fence = d.geofence
    g = m.sub("geofence", ("min_enu_m", "max_enu_m"))
    if g is not None:
        lo = g.vec3("min_enu_m", d.geofence.min_enu_m)
        hi = g.vec3("max_enu_m", d.geofence.max_enu_m)
        for i, axis in enumerate("xyz"):
            if not lo[i] < hi[i]:
                at = g.raw("max_enu_m") or g.raw("min_enu_m") or g.node
                raise ctx.error(
                    at,
                    "limits.geofence",
                    f"min_enu_m must be below max_enu_m on {axis} ({lo[i]:g} >= {hi[i]:g})",
                )
        fence = Geofence(lo, hi)
    return Limits(
        tilt_max_deg=_positive(m, "tilt_max_deg", d.tilt_max_deg, hi=90.0),
        swing_max_deg=_positive(m, "swing_max_deg", d.swing_max_deg, hi=90.0),
        speed_max_m_s=_positive(m, "speed_max_m_s", d.speed_max_m_s, hi=100.0),
        geofence=fence,
    )


def _failsafes(ctx: _Ctx, top: _Map) -> Failsafes:
    d = Failsafes()
    m = top.sub(
        "failsafes",
        (
            "telemetry_timeout_s",
            "load_timeout_s",
            "action",
            "on_interrupt",
            "cable_slack_tol_m",
            "cable_slack_dwell_s",
            "hover_s",
        ),
    )
    if m is None:
        return d
    return Failsafes(
        telemetry_timeout_s=_positive(m, "telemetry_timeout_s", d.telemetry_timeout_s, hi=60.0),
        load_timeout_s=_positive(m, "load_timeout_s", d.load_timeout_s, hi=60.0),
        action=m.string("action", d.action, choices=ACTIONS),
        on_interrupt=m.string("on_interrupt", d.on_interrupt, choices=ACTIONS),
        cable_slack_tol_m=_positive(m, "cable_slack_tol_m", d.cable_slack_tol_m, hi=10.0),
        cable_slack_dwell_s=_nonneg(m, "cable_slack_dwell_s", d.cable_slack_dwell_s, hi=60.0),
        hover_s=_nonneg(m, "hover_s", d.hover_s, hi=600.0),
    )


_LINK_KEYS = ("connect", "backend", "rate_hz", "load_compid", "mpc_thr_hover", "real_hardware")


def _link(ctx: _Ctx, top: _Map) -> LinkConfig:
    d = LinkConfig()
    m = top.sub("link", _LINK_KEYS)
    if m is None:
        return d
    connect = m.string("connect", None, nullable=True)
    if connect is not None:
        _check_url(ctx, m.raw("connect"), connect)
    return LinkConfig(
        connect=connect,
        backend=m.string("backend", d.backend, choices=BACKENDS),
        load_compid=m.integer("load_compid", d.load_compid, 1, 255),
        mpc_thr_hover=m.num("mpc_thr_hover", None, lo=0.0, hi=1.0, lo_open=True, nullable=True),
        real_hardware=m.boolean("real_hardware", d.real_hardware),
    )


def _check_url(ctx: _Ctx, node: yaml.Node | None, url: str) -> None:
    """The link URL grammar is companion.link.url's (the one parser fly uses)."""
    try:
        parse_url(url)
    except UrlError as exc:
        raise ctx.error(node, "link.connect", exc.what + f" (got {url!r})") from None


def _scenario(ctx: _Ctx, top: _Map, params: CargoParams) -> Scenario:
    l = params.cable_length_m
    d = Scenario(uav_pos_enu_m=(0.5 * l, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))
    m = top.sub("scenario", ("uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_deg"))
    if m is None:
        return d
    sc = Scenario(
        uav_pos_enu_m=m.vec3("uav_pos_enu_m", d.uav_pos_enu_m),
        load_pos_enu_m=m.vec3("load_pos_enu_m", d.load_pos_enu_m),
        # the YAML says degrees; the one conversion to the scenario's radians
        uav_yaw_rad=math.radians(m.num("uav_yaw_deg", 0.0, lo=-360.0, hi=360.0)),
    )
    if math.dist(sc.uav_pos_enu_m, sc.load_pos_enu_m) > l + 1e-9:
        at = m.raw("uav_pos_enu_m") or m.raw("load_pos_enu_m")
        raise ctx.error(
            at,
            "scenario.uav_pos_enu_m",
            f"the UAV starts {math.dist(sc.uav_pos_enu_m, sc.load_pos_enu_m):.3g} m "
            f"from the load, farther than the cable length {l:g} m",
        )
    return sc


RATE_HZ_MIN, RATE_HZ_MAX = 1.0, 250.0  # the control rate (fly's --rate has the same range)


def _control_rate(ctx: _Ctx, top: _Map, sim: _Map | None) -> tuple[float, yaml.Node | None]:
    """The one control rate: `sim.control_rate_hz`, or its alias `link.rate_hz` (the same
    meaning; both given must agree). Returns the rate and the node it came from."""
    link = top.sub("link", _LINK_KEYS)
    given: list[tuple[str, _Map]] = [(k, mm) for k, mm in (("control_rate_hz", sim), ("rate_hz", link))
                                     if mm is not None and k in mm]
    d = SimConfig().control_rate_hz
    rates = [(mm.f(k), mm.num(k, d, lo=RATE_HZ_MIN, hi=RATE_HZ_MAX), mm.raw(k)) for k, mm in given]
    if not rates:
        return d, None
    if len(rates) == 2 and rates[0][1] != rates[1][1]:
        raise ctx.error(rates[1][2], rates[1][0], f"{rates[1][1]:g} Hz disagrees with "
                        f"{rates[0][0]} = {rates[0][1]:g} Hz (the same control rate: give one)")
    return rates[0][1], rates[0][2]


def _sim(ctx: _Ctx, top: _Map) -> SimConfig:
    d = SimConfig()
    m = top.sub("sim", ("dt_s", "control_rate_hz", "attitude_path", "duration_max_s", "seed"))
    rate_hz, rate_node = _control_rate(ctx, top, m)
    if m is None:
        return dataclasses.replace(d, control_rate_hz=rate_hz)
    sim = SimConfig(
        dt_s=_positive(m, "dt_s", d.dt_s, hi=0.05),
        control_rate_hz=rate_hz,
        attitude_path=m.string("attitude_path", d.attitude_path, choices=ATTITUDE_PATHS),
        duration_max_s=_positive(m, "duration_max_s", d.duration_max_s, hi=36000.0),
        seed=m.integer("seed", d.seed, 0, 2**63 - 1),
    )
    ratio = 1.0 / (sim.control_rate_hz * sim.dt_s)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        at = rate_node or m.raw("dt_s")
        raise ctx.error(
            at,
            "sim.control_rate_hz",
            f"the control period 1/{sim.control_rate_hz:g} s must be a whole "
            f"number of physics steps dt_s = {sim.dt_s:g} s",
        )
    return sim


def _montecarlo(ctx: _Ctx, top: _Map) -> MonteCarloConfig:
    d = MonteCarloConfig()
    m = top.sub("montecarlo", ("snr_db", "perturb", "disturbance"))
    if m is None:
        return d
    perturb = d.perturb
    pn = m.raw("perturb")
    if pn is not None:
        if not isinstance(pn, yaml.SequenceNode):
            raise ctx.error(pn, "montecarlo.perturb", f"expected a list out of {', '.join(PERTURBED)}")
        items = []
        for i, item in enumerate(pn.value):
            v = ctx.value(item, f"montecarlo.perturb[{i}]")
            if v not in PERTURBED:
                raise ctx.error(
                    item, f"montecarlo.perturb[{i}]", f"must be one of {', '.join(PERTURBED)}, got {v!r}"
                )
            if v in items:
                raise ctx.error(item, f"montecarlo.perturb[{i}]", f"{v} listed twice")
            items.append(v)
        perturb = tuple(items)
    dd = Disturbance()
    dm = m.sub("disturbance", ("model", "force_sigma_n", "torque_sigma_nm", "tau_s"))
    dist = (
        dd
        if dm is None
        else Disturbance(
            model=dm.string("model", dd.model, choices=DISTURBANCE_MODELS),
            force_sigma_n=_nonneg(dm, "force_sigma_n", dd.force_sigma_n, hi=100.0),
            torque_sigma_nm=_nonneg(dm, "torque_sigma_nm", dd.torque_sigma_nm, hi=10.0),
            tau_s=_positive(dm, "tau_s", dd.tau_s, hi=600.0),
        )
    )
    return MonteCarloConfig(
        snr_db=m.num("snr_db", d.snr_db, lo=0.0, hi=200.0, lo_open=True), perturb=perturb, disturbance=dist
    )


# ---------------------------------------------------------------------------------------------
# Entry points


def mission_from_text(text: str, source: str = "<string>", base_dir: str | Path | None = None) -> Mission:
    """Parse mission YAML text; `source` names it in errors, `base_dir` resolves vehicle paths."""
    ctx = _Ctx(source)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError(source, line, "<yaml>", f"invalid YAML: {problem}") from None
    if root is None:
        raise MissionError(source, None, "<file>", "empty mission file")
    top = _Map(ctx, root, "", _TOP)
    mission_dir = Path(base_dir) if base_dir is not None else Path.cwd()
    name = top.string("name", None) or (Path(source).stem if source != "<string>" else "mission")
    vehicle = _vehicle(ctx, top, mission_dir)
    params = cargo_params_from_vehicle(vehicle)
    controller = _controller(ctx, top, params)
    phases, _ = _phases(ctx, top, params)
    limits = _limits(ctx, top)
    scenario = _scenario(ctx, top, params)
    for key, p in (("uav_pos_enu_m", scenario.uav_pos_enu_m), ("load_pos_enu_m", scenario.load_pos_enu_m)):
        if not limits.geofence.contains(p):
            sn = top.sub("scenario", ("uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_deg"))
            at = (sn.raw(key) if sn is not None else None) or top.key_node("limits")
            raise ctx.error(
                at,
                f"scenario.{key}",
                f"{list(p)} is outside the geofence "
                f"{list(limits.geofence.min_enu_m)}..{list(limits.geofence.max_enu_m)}",
            )
    return Mission(
        name=name,
        source=source,
        vehicle=vehicle,
        params=params,
        controller=controller,
        phases=phases,
        limits=limits,
        failsafes=_failsafes(ctx, top),
        link=_link(ctx, top),
        scenario=scenario,
        sim=_sim(ctx, top),
        montecarlo=_montecarlo(ctx, top),
    )


def load_mission(path: str | Path) -> Mission:
    """Read, validate and type a mission file. Raises MissionError (one line) on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(str(p), None, "<file>", "no such mission file") from None
    except UnicodeDecodeError as exc:
        raise MissionError(str(p), None, "<file>", f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise MissionError(str(p), None, "<file>", f"cannot read: {exc.strerror or exc}") from None
    return mission_from_text(text, str(p), p.resolve().parent)


def apply_overrides(
    mission: Mission,
    *,
    controller: str | None = None,
    connect: str | None = None,
    backend: str | None = None,
    rate_hz: float | None = None,
    attitude_path: str | None = None,
    real_hardware: bool | None = None,
    seed: int | None = None,
) -> Mission:
    """The command line's layer of the precedence defaults → file → CLI: every argument that is
    not None replaces the mission's value (`controller` → controller.type, `connect`, `backend`,
    `real_hardware` → link.*, `rate_hz` → sim.control_rate_hz, `attitude_path`, `seed` →
    sim.*). Bad values raise MissionError with file "<command line>" and the option as the
    field, so str() is one line
    `<command line>: --flag: what is wrong`."""
    cli = "<command line>"
    link, sim, ctl = mission.link, mission.sim, mission.controller
    if controller is not None:
        if controller not in CONTROLLER_TYPES:
            raise MissionError(
                cli, None, "--controller", f"must be one of {', '.join(CONTROLLER_TYPES)}, got {controller!r}"
            )
        ctl = dataclasses.replace(ctl, type=controller)
    if connect is not None:
        try:
            parse_url(connect)
        except UrlError as exc:
            raise MissionError(cli, None, "--connect", exc.what + f" (got {connect!r})") from None
        link = dataclasses.replace(link, connect=connect)
    if backend is not None:
        if backend not in BACKENDS:
            raise MissionError(
                cli, None, "--backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}"
            )
        link = dataclasses.replace(link, backend=backend)
    if rate_hz is not None:
        if (isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float)
                or not RATE_HZ_MIN <= rate_hz <= RATE_HZ_MAX):
            raise MissionError(cli, None, "--rate", f"must be between 1 and 250 Hz, got {rate_hz!r}")
        sim = dataclasses.replace(sim, control_rate_hz=float(rate_hz))
    if attitude_path is not None:
        if attitude_path not in ATTITUDE_PATHS:
            raise MissionError(
                cli,
                None,
                "--attitude-path",
                f"must be one of {', '.join(ATTITUDE_PATHS)}, got {attitude_path!r}",
            )
        sim = dataclasses.replace(sim, attitude_path=attitude_path)
    if real_hardware is not None:
        link = dataclasses.replace(link, real_hardware=bool(real_hardware))
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise MissionError(cli, None, "--seed", f"must be an integer 0..2^63-1, got {seed!r}")
        sim = dataclasses.replace(sim, seed=seed)
    return dataclasses.replace(mission, controller=ctl, link=link, sim=sim)
