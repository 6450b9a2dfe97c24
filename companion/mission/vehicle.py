"""The mission's vehicle and controller sections: the plant's nominal `VehicleParams` (a file,
or inline values over one), the controllers' `CargoParams` from it, and the gains of both
controller families resolved defaults → file and validated by the controller factory.
Reads only the vehicle file a mission names. No printing.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from companion.control import gains as gains_mod
from companion.control.factory import GainsError, make_controller_set
from companion.mission.schema import CONTROLLER_TYPES, ControllerConfig, MissionError
from companion.mission.yaml_nodes import (
    NULL_TAG,
    NodeMap,
    YamlContext,
    join_field,
    node_at,
    node_kind,
    split_field,
)
from companion.model.state import CargoParams


def vehicle_section(ctx: YamlContext, top: NodeMap, mission_dir: Path) -> Any:
    from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, ParamsError, load_vehicle, vehicle_from_mapping

    n = top.raw("vehicle")
    try:
        if n is None or n.tag == NULL_TAG:
            return load_vehicle(DEFAULT_VEHICLE_PATH)
        if isinstance(n, yaml.ScalarNode) and n.tag == "tag:yaml.org,2002:str":
            path = (mission_dir / n.value).resolve()
            if not path.is_file():
                raise ctx.error(n, "vehicle", f"no such vehicle file {n.value!r} (looked for {path})")
            return load_vehicle(path)
        if not isinstance(n, yaml.MappingNode):
            raise ctx.error(n, "vehicle", f"expected a file path or a mapping, got {node_kind(ctx, n)}")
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
            fnode = node_at(n, ["file"])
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
            exc.source, exc.line, exc.field or "vehicle", f"{exc.message} (vehicle file of {ctx.file})"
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


def validate_gains(
    ctx: YamlContext, kind: str, gains: dict[str, Any], node: yaml.Node, field: str, params: CargoParams
) -> None:
    """Check a complete gains mapping with the controller factory; errors name the gain's line."""
    try:
        make_controller_set(kind, params, gains)
    except GainsError as exc:
        at = node_at(node, split_field(exc.field)) if exc.field else node
        raise ctx.error(at, join_field(field, exc.field) if exc.field else field, exc.message) from None


# estimation is on unless the mission says `controller.estimation: false` (measured in
# docs/results.md: every robustness target met, Sim 1 ~1 % worse); preview is opt-in
ESTIMATION_DEFAULT = True


def _switch(ctx: YamlContext, m: NodeMap, key: str, allowed: tuple[str, ...], default: bool) -> Any:
    """`controller.estimation` / `controller.preview`: a boolean or a mapping of its settings
    (checked by the factory with the gains); returns what goes under the gains' `options`."""
    n = m.raw(key)
    if n is None or n.tag == NULL_TAG:
        return default
    v = ctx.value(n, f"controller.{key}")
    if isinstance(v, bool):
        return v
    if not isinstance(v, dict):
        raise ctx.error(n, f"controller.{key}", f"expected true, false or a mapping, got {node_kind(ctx, n)}")
    for k in v:
        if k not in allowed:
            raise ctx.error(node_at(n, [str(k)]) or n, f"controller.{key}.{k}",
                            f"unknown setting (expected {', '.join(allowed)})")
    return v


_ESTIMATION_KEYS = ("ki_ratio", "error_clip_m", "max_thrust_frac", "max_horizontal_m_s2", "observer_rad_s")


def controller_section(ctx: YamlContext, top: NodeMap, params: CargoParams) -> ControllerConfig:
    m = top.sub("controller", ("type", "gains", "dq", "geometric", "estimation", "preview"))
    kind = "dq"
    given: dict[str, tuple[dict[str, Any], yaml.Node, str]] = {}
    options: dict[str, Any] = {"estimation": ESTIMATION_DEFAULT}
    if m is not None:
        kind = m.string("type", "dq", choices=CONTROLLER_TYPES)
        options["estimation"] = _switch(ctx, m, "estimation", _ESTIMATION_KEYS, ESTIMATION_DEFAULT)
        pv = _switch(ctx, m, "preview", ("horizon_s",), False)
        if pv is not False:
            options["preview"] = pv
        for key in ("estimation", "preview"):
            if key in options and options[key] is not False:
                try:
                    make_controller_set(kind, params, {"options": {key: options[key]}})
                except (GainsError, ValueError) as exc:
                    msg = exc.message if isinstance(exc, GainsError) else str(exc)
                    raise ctx.error(m.raw(key), f"controller.{key}", msg) from None
        if "gains" in m and kind in m:
            raise ctx.error(
                m.key_node("gains"),
                "controller.gains",
                f"give the {kind} gains either as controller.gains or controller.{kind}, not both",
            )
        for key, k in (("gains", kind), ("dq", "dq"), ("geometric", "geometric")):
            n = m.raw(key)
            if n is None or n.tag == NULL_TAG:
                continue
            if not isinstance(n, yaml.MappingNode):
                raise ctx.error(
                    n, f"controller.{key}", f"expected a mapping of gains, got {node_kind(ctx, n)}"
                )
            given[k] = (ctx.value(n, f"controller.{key}"), n, f"controller.{key}")
    resolved: dict[str, dict[str, Any]] = {}
    for k in CONTROLLER_TYPES:
        base: dict[str, Any]
        if k == "dq":
            dq_default = gains_mod.default_gains("dq", params)
            assert isinstance(dq_default, gains_mod.DQGains)
            base = dict(gains_mod.dq_gains_to_mapping(dq_default))
        else:
            # geometric gains not in the file: matched to the DQ gains (the fair-comparison rule)
            dq_only = {g: v for g, v in resolved["dq"].items() if g != "options"}
            base = dict(gains_mod.geometric_gains_to_mapping(
                gains_mod.match_geometric_gains(gains_mod.parse_dq_gains(dq_only), params)
            ))
        base["options"] = dict(options)
        if k in given:
            data, node, field = given[k]
            # unknown names are reported before merging (a typo must not silently keep a default)
            merged = {**base, **data} if set(data) <= set(base) else data
            if isinstance(data.get("options"), dict):  # per-family options over the section's
                merged["options"] = {**options, **data["options"]}
            validate_gains(ctx, k, merged, node, field, params)
            resolved[k] = merged
        else:
            resolved[k] = base
    return ControllerConfig(kind, resolved["dq"], resolved["geometric"])
