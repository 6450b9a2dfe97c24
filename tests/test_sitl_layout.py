"""The simulator's layering, read from the source: what each folder may import, and the one
exception root of its errors."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from helpers import REPO

from companion.errors import CargoDqError
from sitl_sim.errors import SitlConfigError
from sitl_sim.plant.params import ParamsError
from sitl_sim.plant.scenario import ScenarioError
from sitl_sim.server import SitlConfig

ROOT = REPO / "sitl_sim"

# folder -> module prefixes it must not import (exceptions: allowed prefixes)
RULES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "plant": (("asyncio", "socket", "pymavlink", "companion", "sitl_sim.server", "sitl_sim.wire",
               "sitl_sim.px4"), ("companion.errors",)),
    "px4": (("asyncio", "socket", "pymavlink", "companion", "sitl_sim.server", "sitl_sim.wire"),
            ("companion.algebra", "companion.errors")),
    "wire": (("asyncio", "socket", "sitl_sim.server"), ()),
    "shell": (("asyncio", "socket", "sitl_sim.server", "sitl_sim.clock", "sitl_sim.cli"), ()),
}


def _imports(path: Path) -> list[str]:
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


@pytest.mark.parametrize("folder", sorted(RULES))
def test_folder_imports_only_what_its_docstring_allows(folder: str) -> None:
    banned, allowed = RULES[folder]
    files = sorted((ROOT / folder).glob("*.py"))
    assert files, f"no modules in sitl_sim/{folder}"
    bad = [
        f"{f.name}: {name}"
        for f in files
        for name in _imports(f)
        if any(_under(name, b) for b in banned) and not any(_under(name, a) for a in allowed)
    ]
    assert bad == []


def test_plant_imports_are_checked_on_a_real_import() -> None:
    # the rule above would pass vacuously if the parser saw no imports at all
    assert "sitl_sim.plant.types" in _imports(ROOT / "plant" / "physics.py")


def test_sitl_errors_share_the_project_root_and_keep_one_line() -> None:
    with pytest.raises(CargoDqError) as err:
        SitlConfig(speed=0.0)
    assert isinstance(err.value, SitlConfigError) and isinstance(err.value, ValueError)
    assert str(err.value) == "speed: must be a positive number, got 0.0"
    e = ParamsError("veh.yaml", "m_v_kg", "must be > 0", 3)
    assert isinstance(e, CargoDqError) and str(e) == "veh.yaml:3: m_v_kg: must be > 0"
    assert (e.file, e.line, e.field, e.source) == ("veh.yaml", 3, "m_v_kg", "veh.yaml")
    s = ScenarioError("sc.yaml", "uav_pos_enu_m", "expected a list of 3 numbers")
    assert isinstance(s, CargoDqError) and str(s) == "sc.yaml: uav_pos_enu_m: expected a list of 3 numbers"
