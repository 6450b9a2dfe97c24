"""What the tests share: the repository's paths and shipped missions, and the measuring
scripts of docs/experiments as modules (import as `from helpers import ...`; tests/ is on
the import path as for `_linkpeers`)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "config" / "missions"
SIM1 = MISSIONS / "paper_sim1.yaml"
DELIVERY = MISSIONS / "delivery.yaml"


def experiment(name: str) -> ModuleType:
    """A measuring script of docs/experiments as a module, for a test that bounds the figure the
    script prints (one measurement, not a copy of it in the test)."""
    path = REPO / "docs" / "experiments" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"experiments_{name}", path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module
