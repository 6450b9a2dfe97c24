"""The mission's `phases` section: Setup, Pull, Raise, Track, Hold and the delivery cycle
(Lower, SetDown, Release, Land), each checked with its line. Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

import yaml

from companion.flight.trajectories import TRAJECTORY_TYPES, TrajectoryError, make_trajectory
from companion.mission.schema import (
    RAISE_PROFILES,
    SETUP_PROFILES,
    LandPhase,
    LowerPhase,
    Phases,
    PullPhase,
    RaisePhase,
    SetDownPhase,
    SetupPhase,
    TimedPhase,
    TrackPhase,
)
from companion.mission.yaml_nodes import (
    NULL_TAG,
    NodeMap,
    YamlContext,
    node_at,
    nonneg,
    positive,
    split_field,
)
from companion.model.state import CargoParams

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


PhaseT = TypeVar("PhaseT", bound="DataclassInstance")


def phase_keys(cls: type[DataclassInstance]) -> tuple[str, ...]:
    """A phase's YAML keys are its schema fields: one list, the dataclass."""
    return tuple(f.name for f in dataclasses.fields(cls))


def read_phase(
    m: NodeMap, key: str, default: PhaseT, read: Callable[[NodeMap, PhaseT], PhaseT]
) -> tuple[PhaseT, NodeMap | None]:
    """`phases.<key>` read by `read` over `default` (its fields the allowed keys), or `default`
    when the section is absent or null; with the section's node map for later checks."""
    s = m.sub(key, phase_keys(type(default)))
    return (default if s is None else read(s, default)), s


def phases_section(ctx: YamlContext, top: NodeMap, params: CargoParams) -> tuple[Phases, yaml.Node | None]:
    l = params.cable_length_m
    allowed = ("setup", "pull", "raise", "track", "hold", "lower", "set_down", "release", "land")
    m = top.sub("phases", allowed)
    if m is None:
        return Phases(raise_=RaisePhase(height_m=3.0 * l)), None
    setup, s = read_phase(m, "setup", SetupPhase(), lambda s, d: _setup(s, d, l))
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
    pull, _ = read_phase(m, "pull", PullPhase(), lambda p, d: _pull(p, d, l))
    raise_, r = read_phase(m, "raise", RaisePhase(height_m=3.0 * l), _raise)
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
    track = track_section(ctx, m, params)
    hold, _ = read_phase(m, "hold", TimedPhase(), lambda h, d: _timed(h, d, hi_s=3600.0))
    delivery_keys = [k for k in ("set_down", "release", "land") if k in m]
    if "lower" not in m and delivery_keys:
        k = delivery_keys[0]
        raise ctx.error(
            m.key_node(k),
            f"phases.{k}",
            "the delivery cycle needs phases.lower (use lower: {} for its defaults)",
        )
    lower, _ = read_phase(m, "lower", LowerPhase(), _lower)
    set_down, sd = read_phase(m, "set_down", SetDownPhase(), lambda s, d: _set_down(s, d, l))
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
    release, _ = read_phase(m, "release", TimedPhase(duration_s=1.0), lambda r, d: _timed(r, d, hi_s=600.0))
    land, _ = read_phase(m, "land", LandPhase(), _land)
    # the delivery cycle runs only when `lower` is given in the file
    return (
        Phases(setup, pull, raise_, track, hold, lower if "lower" in m else None, set_down, release, land),
        m.node,
    )


# --- one reader per phase: each field with its range (the defaults are the schema's) --------


def _setup(s: NodeMap, d: SetupPhase, l: float) -> SetupPhase:
    return SetupPhase(
        target_enu_m=s.vec3("target_enu_m", None, nullable=True),
        yaw_deg=s.num("yaw_deg", None, lo=-360.0, hi=360.0, nullable=True),
        profile=s.string("profile", d.profile, choices=SETUP_PROFILES),
        duration_s=positive(s, "duration_s", d.duration_s, hi=600.0),
        pos_tol_m=positive(s, "pos_tol_m", d.pos_tol_m, hi=l),
        vel_tol_m_s=positive(s, "vel_tol_m_s", d.vel_tol_m_s, hi=10.0),
        att_tol_deg=positive(s, "att_tol_deg", d.att_tol_deg, hi=90.0),
        rate_tol_rad_s=positive(s, "rate_tol_rad_s", d.rate_tol_rad_s, hi=100.0),
        cable_tol_m=positive(s, "cable_tol_m", d.cable_tol_m, hi=0.5 * l),
        dwell_s=nonneg(s, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(s, "timeout_s", d.timeout_s, hi=3600.0),
        cable_tol_rel=nonneg(s, "cable_tol_rel", d.cable_tol_rel, hi=0.5),
        swing_tol_deg=positive(s, "swing_tol_deg", d.swing_tol_deg, hi=90.0),
        noise_k=nonneg(s, "noise_k", d.noise_k, hi=10.0),
        window_s=positive(s, "window_s", d.window_s, hi=60.0),
        pos_tol_max_m=positive(s, "pos_tol_max_m", None, hi=l, nullable=True),
        vel_tol_max_m_s=positive(s, "vel_tol_max_m_s", None, hi=10.0, nullable=True),
        retargets=s.integer("retargets", d.retargets, 0, 20),
    )


def _pull(p: NodeMap, d: PullPhase, l: float) -> PullPhase:
    return PullPhase(
        thrust_ratio=positive(p, "thrust_ratio", d.thrust_ratio, hi=3.0),
        cable_tol_m=positive(p, "cable_tol_m", d.cable_tol_m, hi=0.5 * l),
        liftoff_m=positive(p, "liftoff_m", d.liftoff_m, hi=1.0),
        dwell_s=nonneg(p, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(p, "timeout_s", d.timeout_s, hi=3600.0),
        retries=p.integer("retries", d.retries, 0, 20),
    )


def _raise(r: NodeMap, d: RaisePhase) -> RaisePhase:
    return RaisePhase(
        height_m=positive(r, "height_m", d.height_m, hi=100.0),
        profile=r.string("profile", d.profile, choices=RAISE_PROFILES),
        duration_s=positive(r, "duration_s", d.duration_s, hi=600.0),
        v_peak_m_s=positive(r, "v_peak_m_s", d.v_peak_m_s, hi=10.0),
        liftoff_m=positive(r, "liftoff_m", d.liftoff_m, hi=1.0),
        liftoff_timeout_s=positive(r, "liftoff_timeout_s", d.liftoff_timeout_s, hi=600.0),
        settle_tol_m=positive(r, "settle_tol_m", d.settle_tol_m, nullable=True, hi=10.0),
        dwell_s=nonneg(r, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(r, "timeout_s", d.timeout_s, hi=3600.0),
    )


def _timed(t: NodeMap, d: TimedPhase, *, hi_s: float) -> TimedPhase:
    return TimedPhase(nonneg(t, "duration_s", d.duration_s, hi=hi_s))


def _lower(lo: NodeMap, d: LowerPhase) -> LowerPhase:
    return LowerPhase(
        height_m=nonneg(lo, "height_m", d.height_m, hi=10.0),
        speed_m_s=positive(lo, "speed_m_s", d.speed_m_s, hi=10.0),
        settle_tol_m=positive(lo, "settle_tol_m", d.settle_tol_m, nullable=True, hi=10.0),
        dwell_s=nonneg(lo, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(lo, "timeout_s", d.timeout_s, hi=3600.0),
    )


def _set_down(sd: NodeMap, d: SetDownPhase, l: float) -> SetDownPhase:
    return SetDownPhase(
        speed_m_s=positive(sd, "speed_m_s", d.speed_m_s, hi=5.0),
        slack_m=positive(sd, "slack_m", d.slack_m, hi=l),
        cable_tol_m=positive(sd, "cable_tol_m", d.cable_tol_m, hi=l),
        ground_tol_m=positive(sd, "ground_tol_m", d.ground_tol_m, hi=10.0),
        vel_tol_m_s=positive(sd, "vel_tol_m_s", d.vel_tol_m_s, hi=10.0),
        dwell_s=nonneg(sd, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(sd, "timeout_s", d.timeout_s, hi=3600.0),
    )


def _land(la: NodeMap, d: LandPhase) -> LandPhase:
    return LandPhase(
        offset_enu_m=la.vec3("offset_enu_m", None, nullable=True),
        speed_m_s=positive(la, "speed_m_s", d.speed_m_s, hi=5.0),
        touchdown_z_m=la.num("touchdown_z_m", None, nullable=True, lo=-1000.0, hi=1000.0),
        touchdown_tol_m=positive(la, "touchdown_tol_m", d.touchdown_tol_m, hi=1.0),
        vel_tol_m_s=positive(la, "vel_tol_m_s", d.vel_tol_m_s, hi=10.0),
        dwell_s=nonneg(la, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(la, "timeout_s", d.timeout_s, hi=3600.0),
    )


def track_section(ctx: YamlContext, phases: NodeMap, params: CargoParams) -> TrackPhase:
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
        kind = tr.string("type", kind, choices=tuple(sorted(TRAJECTORY_TYPES)))  # given: checked above
        pn = tr.raw("params")
        tparams = {}
        if pn is not None and pn.tag != NULL_TAG:
            pm = NodeMap(ctx, pn, "phases.track.trajectory.params", TRAJECTORY_TYPES[kind])
            tparams = {
                k: ctx.value(v, f"phases.track.trajectory.params.{k}") for k, (_, v) in pm.items.items()
            }
            # build it once from a nominal start to check every parameter now, with its line
            try:
                make_trajectory(kind, tparams, (0.0, 0.0, 1.0))
            except TrajectoryError as exc:
                parts = split_field(exc.field or "")
                at = node_at(pn, parts)
                raise ctx.error(at, f"phases.track.trajectory.params.{exc.field}", exc.message) from None
    return TrackPhase(
        trajectory=kind,
        params=tparams,
        settle_tol_m=positive(t, "settle_tol_m", d.settle_tol_m, nullable=True, hi=10.0),
        dwell_s=nonneg(t, "dwell_s", d.dwell_s, hi=60.0),
        timeout_s=positive(t, "timeout_s", d.timeout_s, hi=36000.0),
    )
