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
from pathlib import Path

import yaml

from companion.mission.phases import phases_section
from companion.mission.schema import (
    ATTITUDE_PATHS,
    BACKENDS,
    CONTROLLER_TYPES,
    ControllerConfig,
    Failsafes,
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
from companion.mission.sections import (
    RATE_HZ_MAX,
    RATE_HZ_MIN,
    SCENARIO_KEYS,
    failsafes_section,
    limits_section,
    link_section,
    montecarlo_section,
    scenario_section,
    sim_section,
    url_problem,
)
from companion.mission.vehicle import cargo_params_from_vehicle, controller_section, vehicle_section
from companion.mission.yaml_nodes import NodeMap, YamlContext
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
    limits = limits_section(ctx, top)
    scenario = scenario_section(ctx, top, params)
    for key, p in (("uav_pos_enu_m", scenario.uav_pos_enu_m), ("load_pos_enu_m", scenario.load_pos_enu_m)):
        if not limits.geofence.contains(p):
            sn = top.sub("scenario", SCENARIO_KEYS)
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
        failsafes=failsafes_section(ctx, top),
        link=link_section(ctx, top, mission_dir),
        scenario=scenario,
        sim=sim_section(ctx, top),
        montecarlo=montecarlo_section(ctx, top),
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
        what = url_problem(connect)
        if what is not None:
            raise MissionError(cli, None, "--connect", what)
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
