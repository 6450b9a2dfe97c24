"""The mission's `phases` section: Setup, Pull, Raise, Track, Hold and the delivery cycle
(Lower, SetDown, Release, Land), each checked with its line. Pure: no I/O.
"""

from __future__ import annotations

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
from companion.mission.yaml_nodes import NodeMap, YamlContext, node_at, nonneg, positive, split_field
from companion.model.state import CargoParams


def phases_section(ctx: YamlContext, top: NodeMap, params: CargoParams) -> tuple[Phases, yaml.Node | None]:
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
            thrust_ratio=positive(p, "thrust_ratio", dp.thrust_ratio, hi=3.0),
            cable_tol_m=positive(p, "cable_tol_m", dp.cable_tol_m, hi=0.5 * l),
            liftoff_m=positive(p, "liftoff_m", dp.liftoff_m, hi=1.0),
            dwell_s=nonneg(p, "dwell_s", dp.dwell_s, hi=60.0),
            timeout_s=positive(p, "timeout_s", dp.timeout_s, hi=3600.0),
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
            height_m=positive(r, "height_m", dr.height_m, hi=100.0),
            profile=r.string("profile", dr.profile, choices=RAISE_PROFILES),
            duration_s=positive(r, "duration_s", dr.duration_s, hi=600.0),
            v_peak_m_s=positive(r, "v_peak_m_s", dr.v_peak_m_s, hi=10.0),
            liftoff_m=positive(r, "liftoff_m", dr.liftoff_m, hi=1.0),
            liftoff_timeout_s=positive(r, "liftoff_timeout_s", dr.liftoff_timeout_s, hi=600.0),
            settle_tol_m=positive(r, "settle_tol_m", dr.settle_tol_m, nullable=True, hi=10.0),
            dwell_s=nonneg(r, "dwell_s", dr.dwell_s, hi=60.0),
            timeout_s=positive(r, "timeout_s", dr.timeout_s, hi=3600.0),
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
    track = track_section(ctx, m, params)
    dh = TimedPhase()
    h = m.sub("hold", ("duration_s",))
    hold = (
        dh
        if h is None
        else TimedPhase(
            nonneg(h, "duration_s", dh.duration_s, hi=3600.0),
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
                height_m=nonneg(lo, "height_m", dl.height_m, hi=10.0),
                speed_m_s=positive(lo, "speed_m_s", dl.speed_m_s, hi=10.0),
                settle_tol_m=positive(lo, "settle_tol_m", dl.settle_tol_m, nullable=True, hi=10.0),
                dwell_s=nonneg(lo, "dwell_s", dl.dwell_s, hi=60.0),
                timeout_s=positive(lo, "timeout_s", dl.timeout_s, hi=3600.0),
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
            speed_m_s=positive(sd, "speed_m_s", ds.speed_m_s, hi=5.0),
            slack_m=positive(sd, "slack_m", ds.slack_m, hi=l),
            cable_tol_m=positive(sd, "cable_tol_m", ds.cable_tol_m, hi=l),
            ground_tol_m=positive(sd, "ground_tol_m", ds.ground_tol_m, hi=10.0),
            vel_tol_m_s=positive(sd, "vel_tol_m_s", ds.vel_tol_m_s, hi=10.0),
            dwell_s=nonneg(sd, "dwell_s", ds.dwell_s, hi=60.0),
            timeout_s=positive(sd, "timeout_s", ds.timeout_s, hi=3600.0),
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
            nonneg(rl, "duration_s", drl.duration_s, hi=600.0),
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
            speed_m_s=positive(la, "speed_m_s", dd.speed_m_s, hi=5.0),
            touchdown_z_m=la.num("touchdown_z_m", None, nullable=True, lo=-1000.0, hi=1000.0),
            touchdown_tol_m=positive(la, "touchdown_tol_m", dd.touchdown_tol_m, hi=1.0),
            vel_tol_m_s=positive(la, "vel_tol_m_s", dd.vel_tol_m_s, hi=10.0),
            dwell_s=nonneg(la, "dwell_s", dd.dwell_s, hi=60.0),
            timeout_s=positive(la, "timeout_s", dd.timeout_s, hi=3600.0),
        )
    )
    return Phases(setup, pull, raise_, track, hold, lower, set_down, release, land), m.node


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
        kind = tr.string("type", None, choices=tuple(sorted(TRAJECTORY_TYPES)))
        pn = tr.raw("params")
        tparams = {}
        if pn is not None and pn.tag != "tag:yaml.org,2002:null":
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
