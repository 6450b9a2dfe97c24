"""The one typed loader for mission YAML (`config/missions/*.yaml`), used by `companion simulate`,
`companion montecarlo` and `companion fly`.

`load_mission(path) -> Mission` composes the YAML node tree (keeping every node's line), walks
it section by section, rejects unknown keys, wrong types and out-of-range values, and raises
`MissionError` whose `str()` is one line `file:line: field.path: what is wrong`. Everything has
a default; precedence is defaults → file → command line (`apply_overrides`). The schema is
documented in docs/missions.md.

Pure core: the only I/O is reading the mission file and the vehicle file it names. No printing.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import yaml

from companion.link.url import UrlError, parse_url
from companion.mission.phases import phases_section
from companion.mission.schema import (
    ACTIONS,
    ATTITUDE_PATHS,
    BACKENDS,
    CONTROLLER_TYPES,
    DISTURBANCE_MODELS,
    PERTURBED,
    ControllerConfig,
    Disturbance,
    Failsafes,
    Geofence,
    LandPhase,
    Limits,
    LinkConfig,
    LinkSigning,
    LowerPhase,
    Mission,
    MissionError,
    MonteCarloConfig,
    Phases,
    PullPhase,
    RaisePhase,
    SetDownPhase,
    SetupPhase,
    SimConfig,
    TimedPhase,
    TrackPhase,
)
from companion.mission.vehicle import cargo_params_from_vehicle, controller_section, vehicle_section
from companion.mission.yaml_nodes import NodeMap, YamlContext, nonneg, positive
from companion.model.state import CargoParams
from sitl_sim.plant.scenario import Scenario

__all__ = [
    "ControllerConfig",
    "Failsafes",
    "LandPhase",
    "Limits",
    "LinkConfig",
    "LinkSigning",
    "LowerPhase",
    "Mission",
    "MissionError",
    "MonteCarloConfig",
    "Phases",
    "PullPhase",
    "RaisePhase",
    "Scenario",
    "SetDownPhase",
    "SetupPhase",
    "SimConfig",
    "TimedPhase",
    "TrackPhase",
    "apply_overrides",
    "load_mission",
    "mission_from_text",
]



# ---------------------------------------------------------------------------------------------
# Sections

_TOP = (
    "name",
    "vehicle",
    "controller",
    "phases",
    "limits",
    "failsafes",
    "link",
    "scenario",
    "sim",
    "montecarlo",
)



def _limits(ctx: YamlContext, top: NodeMap) -> Limits:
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


def _failsafes(ctx: YamlContext, top: NodeMap) -> Failsafes:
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


_LINK_KEYS = (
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


def _link(ctx: YamlContext, top: NodeMap, mission_dir: Path | None = None) -> LinkConfig:
    d = LinkConfig()
    m = top.sub("link", _LINK_KEYS)
    if m is None:
        return d
    connect = m.string("connect", None, nullable=True)
    if connect is not None:
        _check_url(ctx, m.raw("connect"), connect)
    return LinkConfig(
        connect=connect,
        backend=m.string("backend", d.backend, choices=BACKENDS),
        load_compid=m.integer("load_compid", d.load_compid, 1, 255),
        mpc_thr_hover=m.num("mpc_thr_hover", None, lo=0.0, hi=1.0, lo_open=True, nullable=True),
        real_hardware=m.boolean("real_hardware", d.real_hardware),
        signing=_signing(m, mission_dir if mission_dir is not None else Path.cwd()),
    )


def _check_url(ctx: YamlContext, node: yaml.Node | None, url: str) -> None:
    """The link URL grammar is companion.link.url's (the one parser fly uses)."""
    try:
        parse_url(url)
    except UrlError as exc:
        raise ctx.error(node, "link.connect", exc.what + f" (got {url!r})") from None


def _scenario(ctx: YamlContext, top: NodeMap, params: CargoParams) -> Scenario:
    l = params.cable_length_m
    d = Scenario(uav_pos_enu_m=(0.5 * l, 0.0, 0.0), load_pos_enu_m=(0.0, 0.0, 0.0))
    m = top.sub("scenario", ("uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_deg"))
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
    link = top.sub("link", _LINK_KEYS)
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


def _sim(ctx: YamlContext, top: NodeMap) -> SimConfig:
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


def _montecarlo(ctx: YamlContext, top: NodeMap) -> MonteCarloConfig:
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


# ---------------------------------------------------------------------------------------------
# Entry points


def mission_from_text(text: str, source: str = "<string>", base_dir: str | Path | None = None) -> Mission:
    """Parse mission YAML text; `source` names it in errors, `base_dir` resolves vehicle paths."""
    ctx = YamlContext(source)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError(source, line, "<yaml>", f"invalid YAML: {problem}") from None
    if root is None:
        raise MissionError(source, None, "<file>", "empty mission file")
    top = NodeMap(ctx, root, "", _TOP)
    mission_dir = Path(base_dir) if base_dir is not None else Path.cwd()
    name = top.string("name", None) or (Path(source).stem if source != "<string>" else "mission")
    vehicle = vehicle_section(ctx, top, mission_dir)
    params = cargo_params_from_vehicle(vehicle)
    controller = controller_section(ctx, top, params)
    phases, _ = phases_section(ctx, top, params)
    limits = _limits(ctx, top)
    scenario = _scenario(ctx, top, params)
    for key, p in (("uav_pos_enu_m", scenario.uav_pos_enu_m), ("load_pos_enu_m", scenario.load_pos_enu_m)):
        if not limits.geofence.contains(p):
            sn = top.sub("scenario", ("uav_pos_enu_m", "load_pos_enu_m", "uav_yaw_deg"))
            at = (sn.raw(key) if sn is not None else None) or top.key_node("limits")
            raise ctx.error(
                at,
                f"scenario.{key}",
                f"{list(p)} is outside the geofence "
                f"{list(limits.geofence.min_enu_m)}..{list(limits.geofence.max_enu_m)}",
            )
    return Mission(
        name=name,
        source=source,
        vehicle=vehicle,
        params=params,
        controller=controller,
        phases=phases,
        limits=limits,
        failsafes=_failsafes(ctx, top),
        link=_link(ctx, top, mission_dir),
        scenario=scenario,
        sim=_sim(ctx, top),
        montecarlo=_montecarlo(ctx, top),
    )


def load_mission(path: str | Path) -> Mission:
    """Read, validate and type a mission file. Raises MissionError (one line) on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(str(p), None, "<file>", "no such mission file") from None
    except UnicodeDecodeError as exc:
        raise MissionError(str(p), None, "<file>", f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise MissionError(str(p), None, "<file>", f"cannot read: {exc.strerror or exc}") from None
    return mission_from_text(text, str(p), p.resolve().parent)


def _check_choice(flag: str, value: str, choices: tuple[str, ...]) -> None:
    """A command-line option that must be one of `choices`: MissionError on "<command line>"."""
    if value not in choices:
        what = f"must be one of {', '.join(choices)}, got {value!r}"
        raise MissionError("<command line>", None, flag, what)


def apply_overrides(
    mission: Mission,
    *,
    controller: str | None = None,
    connect: str | None = None,
    backend: str | None = None,
    rate_hz: float | None = None,
    attitude_path: str | None = None,
    real_hardware: bool | None = None,
    seed: int | None = None,
    signing_key: str | None = None,
) -> Mission:
    """The command line's layer of the precedence defaults → file → CLI: every argument that is
    not None replaces the mission's value (`controller` → controller.type, `connect`, `backend`,
    `real_hardware` → link.*, `rate_hz` → sim.control_rate_hz, `attitude_path`, `seed` →
    sim.*). Bad values raise MissionError with file "<command line>" and the option as the
    field, so str() is one line
    `<command line>: --flag: what is wrong`."""
    cli = "<command line>"
    link, sim, ctl = mission.link, mission.sim, mission.controller
    if controller is not None:
        _check_choice("--controller", controller, CONTROLLER_TYPES)
        ctl = dataclasses.replace(ctl, type=controller)
    if connect is not None:
        try:
            parse_url(connect)
        except UrlError as exc:
            raise MissionError(cli, None, "--connect", exc.what + f" (got {connect!r})") from None
        link = dataclasses.replace(link, connect=connect)
    if backend is not None:
        _check_choice("--backend", backend, BACKENDS)
        link = dataclasses.replace(link, backend=backend)
    if rate_hz is not None:
        if (isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float)
                or not RATE_HZ_MIN <= rate_hz <= RATE_HZ_MAX):
            raise MissionError(cli, None, "--rate", f"must be between 1 and 250 Hz, got {rate_hz!r}")
        sim = dataclasses.replace(sim, control_rate_hz=float(rate_hz))
    if attitude_path is not None:
        _check_choice("--attitude-path", attitude_path, ATTITUDE_PATHS)
        sim = dataclasses.replace(sim, attitude_path=attitude_path)
    if real_hardware is not None:
        link = dataclasses.replace(link, real_hardware=bool(real_hardware))
    if signing_key is not None:
        if not signing_key:
            raise MissionError(cli, None, "--signing-key", "expected a key file")
        # the flag gives the key; `require` stays the mission's (true when the mission has none)
        require = link.signing.require if link.signing is not None else True
        link = dataclasses.replace(
            link, signing=LinkSigning(str(Path(signing_key).expanduser()), require)
        )
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise MissionError(cli, None, "--seed", f"must be an integer 0..2^63-1, got {seed!r}")
        sim = dataclasses.replace(sim, seed=seed)
    return dataclasses.replace(mission, controller=ctl, link=link, sim=sim)
