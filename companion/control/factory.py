"""Build a controller family from its kind, the nominal parameters and a gains mapping.

`make_controller_set("dq" | "geometric", params, gains)` → ControllerSet(pose, load). `gains=None`
gives the project defaults (companion.control.gains.default_gains: the DQ gains from the stated
pole-placement rule, and for the geometric baseline the same loops matched axis by axis). A bad
mapping raises GainsError(field, message). The mission loader wraps that into its own error.

Accepted gains mappings:
  dq:        {k_pv: {real: [3], dual: [3]}, k_vv: ..., k_pl: ..., k_vl: ...}
  geometric: {k_x, k_v, k_q, k_w, k_R, k_Omega, k_x_uav, k_v_uav}   (physical units), or
             {match_dq: <a dq mapping>}: the geometric gains matched to those DQ gains.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from companion.control.base import ControllerSet
from companion.control.dq_load import DQLoadController
from companion.control.dq_pose import DQPoseController
from companion.control.gains import (
    DQGains,
    GainsError,
    GeometricGains,
    default_gains,
    match_geometric_gains,
    paper_gains,
    parse_dq_gains,
    parse_geometric_gains,
)
from companion.model.state import CargoParams

__all__ = ["KINDS", "GainsError", "default_gains", "make_controller_set", "paper_gains", "resolve_gains"]

KINDS = ("dq", "geometric")


def resolve_gains(
    kind: str, params: CargoParams, gains: Mapping[str, Any] | None
) -> DQGains | GeometricGains:
    """The validated gain set a `make_controller_set(kind, params, gains)` call would use."""
    if kind not in KINDS:
        raise GainsError("type", f"unknown controller kind {kind!r} (expected one of {', '.join(KINDS)})")
    if gains is None:
        return default_gains(kind, params)
    if not isinstance(gains, Mapping):
        raise GainsError("gains", f"expected a mapping, got {type(gains).__name__}")
    if kind == "dq":
        return parse_dq_gains(gains)
    if "match_dq" in gains:
        extra = [k for k in gains if k != "match_dq"]
        if extra:
            raise GainsError(str(extra[0]), "not allowed beside match_dq")
        try:
            dq = parse_dq_gains(gains["match_dq"])
        except GainsError as exc:
            raise GainsError(f"match_dq.{exc.field}", exc.message) from None
        return match_geometric_gains(dq, params)
    return parse_geometric_gains(gains)


def make_controller_set(
    kind: str, params: CargoParams, gains: Mapping[str, Any] | None = None
) -> ControllerSet:
    """The pose (slack cable) and load (taut cable) controllers of one family."""
    resolved = resolve_gains(kind, params, gains)
    if kind == "dq":
        assert isinstance(resolved, DQGains)
        return ControllerSet(
            name="dq", pose=DQPoseController(params, resolved), load=DQLoadController(params, resolved)
        )
    assert isinstance(resolved, GeometricGains)
    # imported lazily: the geometric baseline lives in its own module (another owner)
    from companion.control.geometric import GeometricLoadController, GeometricPoseController

    return ControllerSet(
        name="geometric",
        pose=GeometricPoseController(params, resolved),
        load=GeometricLoadController(params, resolved),
    )
