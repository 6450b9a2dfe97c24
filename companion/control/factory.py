"""Build a controller family from its kind, the nominal parameters and a gains mapping.

`make_controller_set("dq" | "geometric", params, gains)` → ControllerSet(pose, load). `gains=None`
gives the project defaults (companion.control.gains.default_gains: the DQ gains from the stated
pole-placement rule, and for the geometric baseline the same loops matched axis by axis). A bad
mapping raises GainsError(field, message). The mission loader wraps that into its own error.

Accepted gains mappings:
  dq:        {k_pv: {real: [3], dual: [3]}, k_vv: ..., k_pl: ..., k_vl: ...}
  geometric: {k_x, k_v, k_q, k_w, k_R, k_Omega, k_x_uav, k_v_uav}   (physical units), or
             {match_dq: <a dq mapping>}: the geometric gains matched to those DQ gains.
Either mapping may carry an `options` entry (parsed by `parse_options`, not a gain):
  {feedforward: commanded | nominal   (geometric only; companion.control.geometric),
   estimation: {ki_ratio, error_clip_m, max_thrust_frac, max_horizontal_m_s2, observer_rad_s} | true
               (integral action, companion.control.estimation; absent/false: off),
   preview: {horizon_s} | true        (companion.control.preview; needs a reference source)}
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from companion.control.base import Controller, ControllerSet
from companion.control.dq_load import DQLoadController
from companion.control.dq_pose import DQPoseController
from companion.control.estimation import BiasEstimate, EstimationOptions, IntegralController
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
from companion.model.state import CargoParams, Reference, Vec3

if TYPE_CHECKING:
    from companion.control.preview import WindowSource

__all__ = [
    "KINDS", "ControlOptions", "GainsError", "default_gains", "make_controller_set", "paper_gains",
    "parse_options", "resolve_gains", "set_preview_source",
]

KINDS = ("dq", "geometric")


@dataclass(frozen=True, slots=True)
class ControlOptions:
    """Switches beside the gains: the geometric feed-forward variant, integral action, preview."""

    feedforward: str = "commanded"
    estimation: EstimationOptions | None = None
    preview_horizon_s: float | None = None


def _strip_options(gains: Mapping[str, Any] | None) -> Mapping[str, Any] | None:
    if gains is None or not isinstance(gains, Mapping) or "options" not in gains:
        return gains
    rest = {k: v for k, v in gains.items() if k != "options"}
    return rest or None


def parse_options(gains: Mapping[str, Any] | None) -> ControlOptions:
    """The `options` entry of a gains mapping (defaults when absent); GainsError names the field."""
    if gains is None or not isinstance(gains, Mapping) or "options" not in gains:
        return ControlOptions()
    raw = gains["options"]
    if not isinstance(raw, Mapping):
        raise GainsError("options", f"expected a mapping, got {type(raw).__name__}")
    unknown = [k for k in raw if k not in ("feedforward", "estimation", "preview")]
    if unknown:
        raise GainsError(f"options.{unknown[0]}",
                         "unknown option (expected feedforward, estimation, preview)")
    ff = raw.get("feedforward", "commanded")
    if ff not in ("commanded", "nominal"):
        raise GainsError("options.feedforward", f"expected commanded or nominal, got {ff!r}")
    est_raw = raw.get("estimation", False)
    est: EstimationOptions | None
    if est_raw is False or est_raw is None:
        est = None
    elif est_raw is True:
        est = EstimationOptions()
    elif isinstance(est_raw, Mapping):
        try:
            est = EstimationOptions(**{str(k): float(v) for k, v in est_raw.items()})
        except (TypeError, ValueError) as exc:
            raise GainsError("options.estimation", str(exc)) from None
    else:
        raise GainsError("options.estimation",
                         f"expected a mapping or a boolean, got {type(est_raw).__name__}")
    pv_raw = raw.get("preview", False)
    horizon: float | None
    if pv_raw is False or pv_raw is None:
        horizon = None
    elif pv_raw is True:
        horizon = 0.6
    elif isinstance(pv_raw, Mapping) and set(pv_raw) <= {"horizon_s"}:
        try:
            horizon = float(pv_raw.get("horizon_s", 0.6))
        except (TypeError, ValueError):
            raise GainsError("options.preview.horizon_s", "expected a number") from None
        if not horizon > 0.0:
            raise GainsError("options.preview.horizon_s", f"must be > 0, got {horizon}")
    else:
        raise GainsError("options.preview", "expected {horizon_s: number} or a boolean")
    return ControlOptions(feedforward=str(ff), estimation=est, preview_horizon_s=horizon)


def resolve_gains(
    kind: str, params: CargoParams, gains: Mapping[str, Any] | None
) -> DQGains | GeometricGains:
    """The validated gain set a `make_controller_set(kind, params, gains)` call would use."""
    if kind not in KINDS:
        raise GainsError("type", f"unknown controller kind {kind!r} (expected one of {', '.join(KINDS)})")
    gains = _strip_options(gains)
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
    """The pose (slack cable) and load (taut cable) controllers of one family, with the
    `options` of the gains mapping applied (see the module docstring). The laws' kernels compile
    on their first call; `companion.flight.step.build_machine` warms them up before a flight."""
    resolved = resolve_gains(kind, params, gains)
    opts = parse_options(gains)
    pose: Controller
    load: Controller
    if kind == "dq":
        assert isinstance(resolved, DQGains)
        pose, load = DQPoseController(params, resolved), DQLoadController(params, resolved)
        kp_u, kv_u = resolved.k_pv.dual, resolved.k_vv.dual
        kp_l, kv_l = resolved.k_pl.dual, resolved.k_vl.dual
    else:
        assert isinstance(resolved, GeometricGains)
        # imported lazily: the geometric baseline lives in its own module
        from companion.control.geometric import GeometricLoadController, GeometricPoseController

        pose = GeometricPoseController(params, resolved)
        load = GeometricLoadController(params, resolved, feedforward=opts.feedforward)
        mv, m = params.m_v_kg, params.m_total_kg
        kp_u = _per_mass(resolved.k_x_uav, mv)
        kv_u = _per_mass(resolved.k_v_uav, mv)
        kp_l, kv_l = _per_mass(resolved.k_x, m), _per_mass(resolved.k_v, m)
    if opts.preview_horizon_s is not None:
        from companion.control.preview import PreviewController

        load = PreviewController(load, opts.preview_horizon_s)
    if opts.estimation is not None:
        est = BiasEstimate()
        g = params.g_m_s2
        pose = IntegralController(pose, kp_u, kv_u, params.m_v_kg, g, est, opts.estimation)
        load = IntegralController(load, kp_l, kv_l, params.m_total_kg, g, est, opts.estimation, params.m_v_kg)
    return ControllerSet(name=kind, pose=pose, load=load)


def set_preview_source(cs: ControllerSet, source: Callable[[float], Reference] | None,
                       window: WindowSource | None = None) -> bool:
    """Hand the planned reference (absolute time → Reference; and, optionally, its window, see
    `PreviewController.set_source`) to the set's preview, wherever it sits in the wrappers; False
    when the set has no preview."""
    from companion.control.preview import PreviewController

    ctl: object = cs.load
    while not isinstance(ctl, PreviewController):
        if not isinstance(ctl, IntegralController):
            return False
        ctl = ctl.inner
    ctl.set_source(source, window)
    return True


def _per_mass(k: Any, mass_kg: float) -> Vec3:
    """A physical gain (N/m or N s/m, scalar or per axis) per unit mass: ωn² or 2ζωn."""
    v = (k, k, k) if isinstance(k, int | float) else k
    return (float(v[0]) / mass_kg, float(v[1]) / mass_kg, float(v[2]) / mass_kg)
