"""The mission's sections beside `phases` (companion.mission.phases) and `vehicle`/`controller`
(companion.mission.vehicle): limits, failsafes, link, scenario, sim (with the one control rate)
and montecarlo, each checked with its line. Pure: no I/O (the signing key file is only named).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import yaml

from companion.link.url import UrlError, parse_url
from companion.mission.schema import (
    ACTIONS,
    ATTITUDE_PATHS,
    BACKENDS,
    DISTURBANCE_MODELS,
    PERTURBED,
    Disturbance,
    Failsafes,
    Geofence,
    Limits,
    LinkConfig,
    LinkSigning,
    MonteCarloConfig,
    SimConfig,
)
from companion.mission.yaml_nodes import NodeMap, YamlContext, nonneg, positive
from companion.model.state import CargoParams
from sitl_sim.plant.scenario import Scenario


def limits_section(ctx: YamlContext, top: NodeMap) -> Limits:
    d = Limits()
    m = top.sub("limits", ("tilt_max_deg", "swing_max_deg", "speed_max_m_s", "geofence",
                                  "track_error_max_m", "track_error_dwell_s"))
    if m is None:
        return d
    fence = d.geofence
    g = m.sub("geofence", ("min_enu_m", "max_enu_m"))
    if g is not None:
        lo = g.vec3("min_enu_m", d.geofence.min_enu_m)
        hi = g.vec3("max_enu_m", d.geofence.max_enu_m)
        for i, axis in enumerate("xyz"):
            if not lo[i] < hi[i]:
                at = g.raw("max_enu_m") or g.raw("min_enu_m") or g.node
                raise ctx.error(
                    at,
                    "limits.geofence",
                    f"min_enu_m must be below max_enu_m on {axis} ({lo[i]:g} >= {hi[i]:g})",
                )
        fence = Geofence(lo, hi)
    return Limits(
        tilt_max_deg=positive(m, "tilt_max_deg", d.tilt_max_deg, hi=90.0),
        swing_max_deg=positive(m, "swing_max_deg", d.swing_max_deg, hi=90.0),
        speed_max_m_s=positive(m, "speed_max_m_s", d.speed_max_m_s, hi=100.0),
        geofence=fence,
        track_error_max_m=positive(m, "track_error_max_m", d.track_error_max_m, hi=100.0),
        track_error_dwell_s=nonneg(m, "track_error_dwell_s", d.track_error_dwell_s, hi=60.0),
    )


def failsafes_section(ctx: YamlContext, top: NodeMap) -> Failsafes:
    d = Failsafes()
    m = top.sub(
        "failsafes",
        (
            "telemetry_timeout_s",
            "load_timeout_s",
            "action",
            "on_interrupt",
            "cable_slack_tol_m",
            "cable_slack_dwell_s",
            "hover_s",
        ),
    )
    if m is None:
        return d
    return Failsafes(
        telemetry_timeout_s=positive(m, "telemetry_timeout_s", d.telemetry_timeout_s, hi=60.0),
        load_timeout_s=positive(m, "load_timeout_s", d.load_timeout_s, hi=60.0),
        action=m.string("action", d.action, choices=ACTIONS),
        on_interrupt=m.string("on_interrupt", d.on_interrupt, choices=ACTIONS),
        cable_slack_tol_m=positive(m, "cable_slack_tol_m", d.cable_slack_tol_m, hi=10.0),
        cable_slack_dwell_s=nonneg(m, "cable_slack_dwell_s", d.cable_slack_dwell_s, hi=60.0),
        hover_s=nonneg(m, "hover_s", d.hover_s, hi=600.0),
    )


LINK_KEYS = (
    "connect", "backend", "rate_hz", "load_compid", "mpc_thr_hover", "real_hardware", "signing"
)


def _signing(m: NodeMap, mission_dir: Path) -> LinkSigning | None:
    """`link.signing: {key_file, require}`; the key file itself is read when the link opens
    (companion.link.signing.load_key), so a mission can be checked on a machine without it."""
    s = m.sub("signing", ("key_file", "require"))
    if s is None:
        return None
    key_file = s.string("key_file", None)
    if key_file is None:
        raise m.ctx.error(
            m.raw("signing"), s.f("key_file"), "required (the 32-byte key; companion keygen makes one)"
        )
    path = Path(key_file).expanduser()
    if not path.is_absolute():
        path = mission_dir / path
    return LinkSigning(key_file=str(path), require=s.boolean("require", True))


def link_section(ctx: YamlContext, top: NodeMap, mission_dir: Path | None = None) -> LinkConfig:
    d = LinkConfig()
    m = top.sub("link", LINK_KEYS)
    if m is None:
        return d
    connect = m.string("connect", None, nullable=True)
    if connect is not None:
        check_url(ctx, m.raw("connect"), connect)
    return LinkConfig(
        connect=connect,
        backend=m.string("backend", d.backend, choices=BACKENDS),
        load_compid=m.integer("load_compid", d.load_compid, 1, 255),
        mpc_thr_hover=m.num("mpc_thr_hover", None, lo=0.0, hi=1.0, lo_open=True, nullable=True),
        real_hardware=m.boolean("real_hardware", d.real_hardware),
        signing=_signing(m, mission_dir if mission_dir is not None else Path.cwd()),
    )


def check_url(ctx: YamlContext, node: yaml.Node | None, url: str) -> None:
    """The link URL grammar is companion.link.url's (the one parser fly uses)."""
    what = url_problem(url)
    if what is not None:
        raise ctx.error(node, "link.connect", what)


def url_problem(url: str) -> str | None:
    """What is wrong with a link URL (the mission's link.connect, the CLI's --connect), or None."""
    try:
        parse_url(url)
    except UrlError as exc:
        return exc.what + f" (got {url!r})"
    return None


SCENARIO_KEYS = ("uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_deg")


def scenario_section(ctx: YamlContext, top: NodeMap, params: CargoParams) -> Scenario:
    l = params.cable_length_m
    d = Scenario(uav_pos_enu_m=(0.5 * l, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))
    m = top.sub("scenario", SCENARIO_KEYS)
    if m is None:
        return d
    sc = Scenario(
        uav_pos_enu_m=m.vec3("uav_pos_enu_m", d.uav_pos_enu_m),
        load_pos_enu_m=m.vec3("load_pos_enu_m", d.load_pos_enu_m),
        # the YAML says degrees; the one conversion to the scenario's radians
        uav_yaw_rad=math.radians(m.num("uav_yaw_deg", 0.0, lo=-360.0, hi=360.0)),
    )
    if math.dist(sc.uav_pos_enu_m, sc.load_pos_enu_m) > l + 1e-9:
        at = m.raw("uav_pos_enu_m") or m.raw("load_pos_enu_m")
        raise ctx.error(
            at,
            "scenario.uav_pos_enu_m",
            f"the UAV starts {math.dist(sc.uav_pos_enu_m, sc.load_pos_enu_m):.3g} m "
            f"from the load, farther than the cable length {l:g} m",
        )
    return sc


RATE_HZ_MIN, RATE_HZ_MAX = 1.0, 250.0  # the control rate (fly's --rate has the same range)


def _control_rate(ctx: YamlContext, top: NodeMap, sim: NodeMap | None) -> tuple[float, yaml.Node | None]:
    """The one control rate: `sim.control_rate_hz`, or its alias `link.rate_hz` (the same
    meaning; both given must agree). Returns the rate and the node it came from."""
    link = top.sub("link", LINK_KEYS)
    given: list[tuple[str, NodeMap]] = [(k, mm) for k, mm in (("control_rate_hz", sim), ("rate_hz", link))
                                     if mm is not None and k in mm]
    d = SimConfig().control_rate_hz
    rates = [(mm.f(k), mm.num(k, d, lo=RATE_HZ_MIN, hi=RATE_HZ_MAX), mm.raw(k)) for k, mm in given]
    if not rates:
        return d, None
    if len(rates) == 2 and rates[0][1] != rates[1][1]:
        raise ctx.error(rates[1][2], rates[1][0], f"{rates[1][1]:g} Hz disagrees with "
                        f"{rates[0][0]} = {rates[0][1]:g} Hz (the same control rate: give one)")
    return rates[0][1], rates[0][2]


def sim_section(ctx: YamlContext, top: NodeMap) -> SimConfig:
    d = SimConfig()
    m = top.sub("sim", ("dt_s", "control_rate_hz", "attitude_path", "duration_max_s", "seed"))
    rate_hz, rate_node = _control_rate(ctx, top, m)
    if m is None:
        return dataclasses.replace(d, control_rate_hz=rate_hz)
    sim = SimConfig(
        dt_s=positive(m, "dt_s", d.dt_s, hi=0.05),
        control_rate_hz=rate_hz,
        attitude_path=m.string("attitude_path", d.attitude_path, choices=ATTITUDE_PATHS),
        duration_max_s=positive(m, "duration_max_s", d.duration_max_s, hi=36000.0),
        seed=m.integer("seed", d.seed, 0, 2**63 - 1),
    )
    ratio = 1.0 / (sim.control_rate_hz * sim.dt_s)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        at = rate_node or m.raw("dt_s")
        raise ctx.error(
            at,
            "sim.control_rate_hz",
            f"the control period 1/{sim.control_rate_hz:g} s must be a whole "
            f"number of physics steps dt_s = {sim.dt_s:g} s",
        )
    return sim


def montecarlo_section(ctx: YamlContext, top: NodeMap) -> MonteCarloConfig:
    d = MonteCarloConfig()
    m = top.sub("montecarlo", ("snr_db", "perturb", "disturbance"))
    if m is None:
        return d
    perturb = d.perturb
    pn = m.raw("perturb")
    if pn is not None:
        if not isinstance(pn, yaml.SequenceNode):
            raise ctx.error(pn, "montecarlo.perturb", f"expected a list out of {', '.join(PERTURBED)}")
        items = []
        for i, item in enumerate(pn.value):
            v = ctx.value(item, f"montecarlo.perturb[{i}]")
            if v not in PERTURBED:
                raise ctx.error(
                    item, f"montecarlo.perturb[{i}]", f"must be one of {', '.join(PERTURBED)}, got {v!r}"
                )
            if v in items:
                raise ctx.error(item, f"montecarlo.perturb[{i}]", f"{v} listed twice")
            items.append(v)
        perturb = tuple(items)
    dd = Disturbance()
    dm = m.sub("disturbance", ("model", "force_sigma_n", "torque_sigma_nm", "tau_s"))
    dist = (
        dd
        if dm is None
        else Disturbance(
            model=dm.string("model", dd.model, choices=DISTURBANCE_MODELS),
            force_sigma_n=nonneg(dm, "force_sigma_n", dd.force_sigma_n, hi=100.0),
            torque_sigma_nm=nonneg(dm, "torque_sigma_nm", dd.torque_sigma_nm, hi=10.0),
            tau_s=positive(dm, "tau_s", dd.tau_s, hi=600.0),
        )
    )
    return MonteCarloConfig(
        snr_db=m.num("snr_db", d.snr_db, lo=0.0, hi=200.0, lo_open=True), perturb=perturb, disturbance=dist
    )
