"""Vehicle parameter loader: the paper's values, derived quantities, and one-line errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from sitl_sim.plant.params import (
    DEFAULT_VEHICLE_PATH,
    ParamsError,
    VehicleParams,
    load_vehicle,
    vehicle_from_mapping,
)


def _default_mapping() -> dict:
    return yaml.safe_load(DEFAULT_VEHICLE_PATH.read_text())


def test_default_file_has_the_papers_table1_values() -> None:
    p = load_vehicle()
    assert isinstance(p, VehicleParams)
    assert (p.m_v_kg, p.m_l_kg, p.cable_length_m, p.g_m_s2) == (0.7, 0.05, 0.3, 9.81)
    assert p.inertia_diag_kg_m2 == (0.005, 0.007, 0.006)
    assert p.m_total_kg == pytest.approx(0.75, abs=1e-15)


def test_derived_quantities() -> None:
    p = load_vehicle(DEFAULT_VEHICLE_PATH)
    assert p.max_total_thrust_n == pytest.approx(4.0 * p.max_thrust_per_rotor_n)
    assert p.hover_thrust_norm == pytest.approx(p.m_v_kg * p.g_m_s2 / p.max_total_thrust_n)
    # the chosen rotors lift about 2.5 times the loaded weight
    assert 2.2 < p.max_total_thrust_n / (p.m_total_kg * p.g_m_s2) < 2.8
    w_max = math.sqrt(p.max_thrust_per_rotor_n / p.thrust_coeff_n_s2_rad2)
    assert p.max_rotor_speed_rad_s == pytest.approx(w_max)


def _write(tmp_path: Path, data: dict, text: str | None = None) -> Path:
    f = tmp_path / "veh.yaml"
    f.write_text(text if text is not None else yaml.safe_dump(data, sort_keys=False))
    return f


def test_unknown_key_reports_file_line_and_field(tmp_path: Path) -> None:
    text = DEFAULT_VEHICLE_PATH.read_text() + "\nmass_kg: 1.0\n"
    f = _write(tmp_path, {}, text)
    with pytest.raises(ParamsError) as ei:
        load_vehicle(f)
    n_lines = len(text.splitlines())
    msg = str(ei.value)
    assert msg.startswith(f"{f}:{n_lines}: mass_kg: unknown key")
    assert "\n" not in msg


def test_missing_key(tmp_path: Path) -> None:
    data = _default_mapping()
    del data["motor_time_constant_s"]
    with pytest.raises(ParamsError, match=r"veh\.yaml: motor_time_constant_s: missing required key"):
        load_vehicle(_write(tmp_path, data))


@pytest.mark.parametrize(
    ("field", "value", "what"),
    [
        ("m_v_kg", -0.7, "out of range"),
        ("m_l_kg", 0.0, "out of range"),
        ("cable_length_m", "long", "expected a number"),
        ("inertia_diag_kg_m2", [0.005, 0.007], "list of 3 numbers"),
        ("inertia_diag_kg_m2", [0.005, -0.007, 0.006], "out of range"),
        ("rotor_layout", "h", "unsupported layout"),
        ("motor_time_constant_s", True, "expected a number"),
        ("ground_friction_coeff", -0.1, "out of range"),
        ("g_m_s2", float("nan"), "finite"),
    ],
)
def test_bad_values(tmp_path: Path, field: str, value: object, what: str) -> None:
    data = _default_mapping()
    data[field] = value
    with pytest.raises(ParamsError) as ei:
        load_vehicle(_write(tmp_path, data))
    assert ei.value.field == field
    assert what in str(ei.value)
    assert ei.value.line is not None and ei.value.line >= 1


def test_underpowered_vehicle_is_rejected() -> None:
    data = _default_mapping()
    data["max_thrust_per_rotor_n"] = 1.5  # 6 N total < 7.36 N loaded weight
    with pytest.raises(ParamsError, match="max_thrust_per_rotor_n: total thrust"):
        vehicle_from_mapping(data, "mission.yaml")


def test_inline_mapping_and_optional_defaults() -> None:
    data = _default_mapping()
    for k in ("uav_drag_coeff_n_s_m", "load_drag_coeff_n_s_m", "ground_friction_coeff", "name"):
        data.pop(k)
    p = vehicle_from_mapping(data, "missions/lift.yaml", lines={"m_v_kg": 12})
    assert p.uav_drag_coeff_n_s_m == 0.0 and p.ground_friction_coeff == 0.5
    assert p.name == "lift"
    data["m_v_kg"] = 0
    with pytest.raises(ParamsError) as ei:
        vehicle_from_mapping(data, "missions/lift.yaml", lines={"m_v_kg": 12})
    assert str(ei.value).startswith("missions/lift.yaml:12: m_v_kg: ")


def test_not_a_mapping_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match="expected a mapping"):
        vehicle_from_mapping([1, 2], "x.yaml")
    f = _write(tmp_path, {}, "m_v_kg: [1, 2\n")
    with pytest.raises(ParamsError, match="invalid YAML"):
        load_vehicle(f)
    with pytest.raises(ParamsError, match="cannot read"):
        load_vehicle(tmp_path / "nope.yaml")
