"""Vehicle parameters for the simulator: one frozen dataclass and one typed YAML loader.

The YAML files live in `config/vehicles/`. Every key is checked: missing required keys, unknown
keys, wrong types and out-of-range values raise `ParamsError`, whose `str()` is one line
`file:line: field: what is wrong` (the line is given when it is known).

No I/O other than reading the YAML file; no printing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from companion.errors import CargoDqError

__all__ = [
    "DEFAULT_VEHICLE_PATH",
    "ParamsError",
    "VehicleParams",
    "load_px4_params",
    "load_vehicle",
    "read_yaml_file",
    "vehicle_from_mapping",
]

DEFAULT_VEHICLE_PATH: Path = (Path(__file__).resolve().parents[2] / "config" / "vehicles"
                              / "paper_table1.yaml")

ROTOR_LAYOUTS = ("x",)
PX4_PARAMS_KEY = "px4_params"


class ParamsError(CargoDqError, ValueError):
    """A bad vehicle parameter. `str()` is `file:line: field: what is wrong` (line when known)."""

    def __init__(self, source: str, field: str, message: str, line: int | None = None) -> None:
        self.source = source
        super().__init__(message, file=source, line=line, field=field)


@dataclass(frozen=True)
class VehicleParams:
    """A quadrotor with a cable-suspended point-mass load.

    Rotor model (steady state, PX4 THR_MDL_FAC = 0): rotor i's thrust is its normalised command
    u_i in [0, 1] times `max_thrust_per_rotor_n` (times a per-motor efficiency the simulator may
    scale for fault injection), reached through a first-order lag of `motor_time_constant_s`.
    Rotor speed is w_i = sqrt(T_i / thrust_coeff); its drag torque about body z is
    torque_coeff * w_i**2 = (torque_coeff / thrust_coeff) * T_i, with the sign set by the spin
    direction of the PX4 quad-X layout.
    """

    name: str
    m_v_kg: float
    m_l_kg: float
    cable_length_m: float
    inertia_diag_kg_m2: tuple[float, float, float]
    g_m_s2: float
    arm_length_m: float
    rotor_layout: str
    thrust_coeff_n_s2_rad2: float
    torque_coeff_nm_s2_rad2: float
    max_thrust_per_rotor_n: float
    motor_time_constant_s: float
    # optional (defaults below): linear drag on each body and the load/ground friction coefficient
    uav_drag_coeff_n_s_m: float = 0.0
    load_drag_coeff_n_s_m: float = 0.0
    ground_friction_coeff: float = 0.5

    @property
    def m_total_kg(self) -> float:
        return self.m_v_kg + self.m_l_kg

    @property
    def max_total_thrust_n(self) -> float:
        return 4.0 * self.max_thrust_per_rotor_n

    @property
    def hover_thrust_norm(self) -> float:
        """Normalised collective thrust that holds the vehicle alone in hover (PX4's MPC_THR_HOVER)."""
        return self.m_v_kg * self.g_m_s2 / self.max_total_thrust_n

    @property
    def torque_to_thrust_m(self) -> float:
        """Rotor drag torque per newton of thrust: torque_coeff / thrust_coeff."""
        return self.torque_coeff_nm_s2_rad2 / self.thrust_coeff_n_s2_rad2

    @property
    def max_rotor_speed_rad_s(self) -> float:
        return math.sqrt(self.max_thrust_per_rotor_n / self.thrust_coeff_n_s2_rad2)


# field name -> (kind, lower bound, upper bound, lower inclusive, required)
_NUM = "number"
_SPEC: dict[str, tuple[str, float, float, bool, bool]] = {
    "name": ("str", 0, 0, True, False),
    "m_v_kg": (_NUM, 0.0, 1000.0, False, True),
    "m_l_kg": (_NUM, 0.0, 1000.0, False, True),
    "cable_length_m": (_NUM, 0.0, 100.0, False, True),
    "inertia_diag_kg_m2": ("vec3", 0.0, 1000.0, False, True),
    "g_m_s2": (_NUM, 0.0, 100.0, False, True),
    "arm_length_m": (_NUM, 0.0, 10.0, False, True),
    "rotor_layout": ("str", 0, 0, True, True),
    "thrust_coeff_n_s2_rad2": (_NUM, 0.0, 1.0, False, True),
    "torque_coeff_nm_s2_rad2": (_NUM, 0.0, 1.0, False, True),
    "max_thrust_per_rotor_n": (_NUM, 0.0, 10000.0, False, True),
    "motor_time_constant_s": (_NUM, 0.0, 1.0, False, True),
    "uav_drag_coeff_n_s_m": (_NUM, 0.0, 100.0, True, False),
    "load_drag_coeff_n_s_m": (_NUM, 0.0, 100.0, True, False),
    "ground_friction_coeff": (_NUM, 0.0, 10.0, True, False),
}
assert set(_SPEC) == {f.name for f in fields(VehicleParams)}


def _number(value: Any, source: str, field: str, line: int | None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParamsError(source, field, f"expected a number, got {value!r}", line)
    x = float(value)
    if not math.isfinite(x):
        raise ParamsError(source, field, f"must be finite, got {value!r}", line)
    return x


def _check_range(x: float, spec: tuple[str, float, float, bool, bool], source: str, field: str,
                 line: int | None) -> None:
    _, lo, hi, lo_incl, _ = spec
    ok_lo = x >= lo if lo_incl else x > lo
    if not ok_lo or x > hi:
        lo_txt = f">= {lo:g}" if lo_incl else f"> {lo:g}"
        raise ParamsError(source, field, f"{x:g} is out of range (must be {lo_txt} and <= {hi:g})", line)


def vehicle_from_mapping(data: Any, source: str, lines: dict[str, int] | None = None) -> VehicleParams:
    """Build `VehicleParams` from a mapping (e.g. an inline `vehicle:` block of a mission YAML).

    `source` names where the mapping came from (used in error messages); `lines` optionally maps
    keys to their line numbers in that file.
    """
    lines = lines or {}
    if not isinstance(data, dict):
        raise ParamsError(source, "<vehicle>", f"expected a mapping of parameters, got {type(data).__name__}")
    for key in data:
        if key == PX4_PARAMS_KEY:  # read by load_px4_params (PX4 SITL runs), not a plant parameter
            continue
        if key not in _SPEC:
            known = ", ".join(sorted(_SPEC))
            raise ParamsError(source, str(key), f"unknown key (known keys: {known})", lines.get(str(key)))
    for key, spec in _SPEC.items():
        if spec[4] and key not in data:
            raise ParamsError(source, key, "missing required key")
    out: dict[str, Any] = {}
    for key, spec in _SPEC.items():
        if key not in data:
            continue
        value = data[key]
        line = lines.get(key)
        kind = spec[0]
        if kind == "str":
            if not isinstance(value, str) or not value:
                raise ParamsError(source, key, f"expected a non-empty string, got {value!r}", line)
            out[key] = value
        elif kind == "vec3":
            if not isinstance(value, list | tuple) or len(value) != 3:
                raise ParamsError(source, key, f"expected a list of 3 numbers, got {value!r}", line)
            vec = tuple(_number(v, source, key, line) for v in value)
            for v in vec:
                _check_range(v, spec, source, key, line)
            out[key] = vec
        else:
            x = _number(value, source, key, line)
            _check_range(x, spec, source, key, line)
            out[key] = x
    if out["rotor_layout"] not in ROTOR_LAYOUTS:
        raise ParamsError(source, "rotor_layout", f"unsupported layout {out['rotor_layout']!r} "
                          f"(supported: {', '.join(ROTOR_LAYOUTS)})", lines.get("rotor_layout"))
    out.setdefault("name", Path(source).stem if source else "vehicle")
    params = VehicleParams(**out)
    if params.max_total_thrust_n <= params.m_total_kg * params.g_m_s2:
        raise ParamsError(source, "max_thrust_per_rotor_n",
                          f"total thrust {params.max_total_thrust_n:g} N cannot lift the vehicle and load "
                          f"({params.m_total_kg * params.g_m_s2:g} N)", lines.get("max_thrust_per_rotor_n"))
    return params


def _key_lines(node: yaml.Node) -> dict[str, int]:
    out: dict[str, int] = {}
    if isinstance(node, yaml.MappingNode):
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode):
                out[str(key_node.value)] = key_node.start_mark.line + 1
    return out


def read_yaml_file(
    path: str | Path, error: Callable[[str, str, str, int | None], Exception]
) -> tuple[Any, dict[str, int]]:
    """The parsed YAML of `path` (None when empty) and the line of each top-level key. A file that
    cannot be read or parsed raises `error(source, "<file>" | "<yaml>", message, line)` (ParamsError,
    sitl_sim.plant.scenario.ScenarioError)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error(source, "<file>", f"cannot read: {exc.strerror or exc}", None) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise error(source, "<yaml>", f"invalid YAML: {problem}", line) from None
    return data, (_key_lines(node) if node is not None else {})


def load_vehicle(path: str | Path = DEFAULT_VEHICLE_PATH) -> VehicleParams:
    """Read and validate a vehicle YAML file."""
    source = str(Path(path))
    data, lines = read_yaml_file(source, ParamsError)
    if data is None:
        raise ParamsError(source, "<file>", "empty file")
    return vehicle_from_mapping(data, source, lines)


def load_px4_params(path: str | Path = DEFAULT_VEHICLE_PATH) -> dict[str, float]:
    """The vehicle file's optional `px4_params:` mapping (PX4 parameter NAME: number), checked:
    names are PX4-style (upper case, digits, `_`, at most 16 characters), values finite numbers."""
    source = str(Path(path))
    data, lines = read_yaml_file(source, ParamsError)
    if not isinstance(data, dict) or PX4_PARAMS_KEY not in data:
        return {}
    block = data[PX4_PARAMS_KEY]
    line = lines.get(PX4_PARAMS_KEY)
    if not isinstance(block, dict):
        raise ParamsError(source, PX4_PARAMS_KEY, f"expected a mapping NAME: value, got {block!r}", line)
    out: dict[str, float] = {}
    for name, value in block.items():
        field = f"{PX4_PARAMS_KEY}.{name}"
        if not isinstance(name, str) or not name or len(name) > 16 or not all(
                c.isupper() or c.isdigit() or c == "_" for c in name):
            raise ParamsError(source, field, "PX4 parameter names are upper case, digits and _, "
                              "at most 16 characters", line)
        out[name] = _number(value, source, field, line)
    return out
