"""Initial placement of the UAV and the load for the simulator (a small YAML file or a mapping).

Keys (all optional): ``uav_pos_enu_m: [x, y, z]``, ``load_pos_enu_m: [x, y, z]``,
``uav_yaw_rad``, ``home: {lat_deg, lon_deg, alt_m}``, ``name``. The default is the start of the
paper's Table I: the load at the origin on the ground, the UAV on the ground at (l/2, 0, 0)
(cable slack), identity attitude, everything at rest. Bad input raises `ScenarioError`, whose
str() is one line ``file:line: field: what is wrong``. Pure apart from reading the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.errors import CargoDqError
from sitl_sim.plant.params import read_yaml_file
from sitl_sim.plant.types import Vec3

DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
_KEYS = ("name", "uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_rad", "home")
_HOME_KEYS = ("lat_deg", "lon_deg", "alt_m")


class ScenarioError(CargoDqError, ValueError):
    """A bad scenario file or field. `str()` is `file:line: field: what is wrong` (line when known)."""

    def __init__(self, source: str, field: str, message: str, line: int | None = None) -> None:
        self.source = source
        super().__init__(message, file=source, line=line, field=field)


@dataclass(frozen=True, slots=True)
class Scenario:
    uav_pos_enu_m: Vec3
    load_pos_enu_m: Vec3
    uav_yaw_rad: float = 0.0
    home_lat_deg: float = DEFAULT_HOME[0]
    home_lon_deg: float = DEFAULT_HOME[1]
    home_alt_m: float = DEFAULT_HOME[2]
    name: str = "table1_start"

    @property
    def uav_quat_wxyz(self) -> tuple[float, float, float, float]:
        h = 0.5 * self.uav_yaw_rad
        return (math.cos(h), 0.0, 0.0, math.sin(h))


def default_scenario(cable_length_m: float) -> Scenario:
    """Table I's start: load at the origin on the ground, UAV on the ground at (l/2, 0, 0)."""
    return Scenario(uav_pos_enu_m=(0.5 * cable_length_m, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))


def _vec(value: Any, source: str, field: str, line: int | None) -> Vec3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ScenarioError(source, field, f"expected a list of 3 numbers, got {value!r}", line)
    x, y, z = (_num(v, source, field, line) for v in value)
    return (x, y, z)


def _num(value: Any, source: str, field: str, line: int | None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise ScenarioError(source, field, f"expected a finite number, got {value!r}", line)
    return float(value)


def scenario_from_mapping(
    data: Any, source: str, cable_length_m: float, lines: dict[str, int] | None = None
) -> Scenario:
    """Build a `Scenario` from a mapping (e.g. a mission's ``scenario:`` block); missing keys
    take the Table I defaults. The UAV must be within the cable length of the load."""
    lines = lines or {}
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(source, "<scenario>", f"expected a mapping, got {type(data).__name__}")
    for key in data:
        if key not in _KEYS:
            raise ScenarioError(
                source, str(key), f"unknown key (known: {', '.join(_KEYS)})", lines.get(str(key))
            )
    base = default_scenario(cable_length_m)
    uav = (
        _vec(data["uav_pos_enu_m"], source, "uav_pos_enu_m", lines.get("uav_pos_enu_m"))
        if "uav_pos_enu_m" in data
        else base.uav_pos_enu_m
    )
    load = (
        _vec(data["load_pos_enu_m"], source, "load_pos_enu_m", lines.get("load_pos_enu_m"))
        if "load_pos_enu_m" in data
        else base.load_pos_enu_m
    )
    yaw = (
        _num(data["uav_yaw_rad"], source, "uav_yaw_rad", lines.get("uav_yaw_rad"))
        if "uav_yaw_rad" in data
        else 0.0
    )
    home = list(DEFAULT_HOME)
    if "home" in data:
        h = data["home"]
        hl = lines.get("home")
        if not isinstance(h, dict):
            raise ScenarioError(source, "home", f"expected a mapping with {', '.join(_HOME_KEYS)}", hl)
        for k in h:
            if k not in _HOME_KEYS:
                raise ScenarioError(source, f"home.{k}", f"unknown key (known: {', '.join(_HOME_KEYS)})", hl)
        for i, k in enumerate(_HOME_KEYS):
            if k in h:
                home[i] = _num(h[k], source, f"home.{k}", hl)
        if not -90.0 <= home[0] <= 90.0:
            raise ScenarioError(source, "home.lat_deg", f"{home[0]:g} out of range -90..90", hl)
        if not -180.0 <= home[1] <= 180.0:
            raise ScenarioError(source, "home.lon_deg", f"{home[1]:g} out of range -180..180", hl)
    for field, p in (("uav_pos_enu_m", uav), ("load_pos_enu_m", load)):
        if p[2] < 0.0:
            raise ScenarioError(
                source, field, f"z = {p[2]:g} m is below the ground (z >= 0)", lines.get(field)
            )
    d = math.dist(uav, load)
    if d > cable_length_m * (1.0 + 1e-9):
        raise ScenarioError(
            source,
            "uav_pos_enu_m",
            f"UAV is {d:.3f} m from the load, more than the cable length {cable_length_m:g} m",
            lines.get("uav_pos_enu_m"),
        )
    name = str(data.get("name", Path(source).stem if source else "scenario"))
    return Scenario(
        uav_pos_enu_m=uav,
        load_pos_enu_m=load,
        uav_yaw_rad=yaw,
        home_lat_deg=home[0],
        home_lon_deg=home[1],
        home_alt_m=home[2],
        name=name,
    )


def load_scenario(path: str | Path, cable_length_m: float) -> Scenario:
    """Read and validate a scenario YAML file."""
    data, lines = read_yaml_file(path, ScenarioError)
    return scenario_from_mapping(data, str(path), cable_length_m, lines)
