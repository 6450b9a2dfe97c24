"""Mission loader: shipped missions load, defaults and precedence, and a corpus of malformed
missions (tests/bad_missions/*.yaml) each rejected with one line `file:line: field: message`.

Each bad mission's first line is `# expect: LINE FIELD` (LINE `-` when no line applies).
"""

from __future__ import annotations

import math
import pickle
import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO

from companion import cli
from companion.flight.modes import ModeMachine
from companion.mission.load import MissionError, apply_overrides, load_mission, mission_from_text
from companion.model.state import CargoParams

MISSIONS = REPO / "config" / "missions"
BAD = sorted((Path(__file__).resolve().parent / "bad_missions").glob("*.yaml"))


def expectation(path: Path) -> tuple[int | None, str]:
    first = path.read_text(encoding="utf-8").splitlines()[0]
    m = re.match(r"# expect: (\S+) (\S+)$", first)
    assert m, f"{path.name}: first line must be '# expect: LINE FIELD'"
    return (None if m.group(1) == "-" else int(m.group(1))), m.group(2)


def test_corpus_is_big_enough():
    assert len(BAD) >= 30


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_mission_one_line_error(path: Path):
    line, field = expectation(path)
    with pytest.raises(MissionError) as ei:
        load_mission(path)
    err = ei.value
    text = str(err)
    assert "\n" not in text and "Traceback" not in text
    assert err.file == str(path) and err.field == field and err.line == line, text
    where = f"{path}:{line}" if line is not None else str(path)
    assert text.startswith(f"{where}: {field}: ") and len(text) > len(where) + len(field) + 6


@pytest.mark.parametrize("path", BAD[::3], ids=[p.stem for p in BAD[::3]])
def test_bad_mission_through_the_cli(path: Path, capsys):
    """`companion simulate` and `companion fly` print the same one line and exit 2."""
    line, field = expectation(path)
    for command in ("simulate", "fly"):
        rc = cli.main([command, str(path)])
        out = capsys.readouterr()
        assert rc != 0
        lines = [x for x in out.err.splitlines() if x.strip()]
        assert len(lines) == 1 and "Traceback" not in out.err, out.err
        where = f"{path}:{line}" if line is not None else str(path)
        assert f"{where}: {field}: " in lines[0]


def test_bad_mission_subprocess_has_no_traceback():
    path = next(p for p in BAD if "gain_negative" in p.name)
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "simulate", str(path)],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert f"{path}:5: controller.gains.k_pv.dual[2]:" in proc.stderr


def test_missing_file():
    with pytest.raises(MissionError) as ei:
        load_mission(REPO / "nope.yaml")
    assert str(ei.value).endswith("nope.yaml: <file>: no such mission file")


@pytest.mark.parametrize("name", ["paper_sim1", "paper_sim1_literal", "delivery", "lemniscate", "circle"])
def test_shipped_missions_load(name: str):
    m = load_mission(MISSIONS / f"{name}.yaml")
    assert m.name == name
    assert m.params == CargoParams(0.7, 0.05, 0.3, (0.005, 0.007, 0.006), 9.81)
    assert m.scenario.uav_pos_enu_m == (0.15, 0.0, 0.0) and m.scenario.load_pos_enu_m == (0.0, 0.0, 0.0)
    assert set(m.controller.dq_gains) == {"k_pv", "k_vv", "k_pl", "k_vl", "options"}
    assert m.controller.dq_gains["options"]["estimation"] is True  # on by default
    assert set(m.controller.geometric_gains) >= {"k_x", "k_v", "k_q", "k_w", "k_R", "k_Omega"}
    assert m.phases.delivery == (name == "delivery")
    # the controllers it names can be built from it
    from companion.control.factory import make_controller_set

    for kind in ("dq", "geometric"):
        cs = make_controller_set(kind, m.params, m.controller.gains_for(kind))
        ModeMachine(m, cs, m.params)


def test_paper_literal_is_table1():
    m = load_mission(MISSIONS / "paper_sim1_literal.yaml")
    g = m.controller.dq_gains
    assert g["k_pv"] == {"real": [10, 10, 10], "dual": [1, 1, 4]}
    assert g["k_vv"] == {"real": [1, 1, 1], "dual": [1, 1, 4]}
    assert g["k_pl"] == {"real": [2, 2, 2], "dual": [1, 1, 4]}
    assert g["k_vl"] == {"real": [0.5, 0.5, 0.5], "dual": [1, 1, 4]}
    assert m.phases.raise_.profile == "literal" and m.phases.raise_.v_peak_m_s == 0.5
    assert m.phases.setup.target_enu_m == (0.0, 0.0, 0.3) and m.phases.setup.profile == "step"
    assert 1.0 / m.sim.control_rate_hz == pytest.approx(0.01)
    assert m.phases.track.trajectory == "paper_table1"
    # geometric gains matched to these DQ gains: k_x = m · dual part of k_pl, k_q = m_v l · real part
    geo = m.controller.geometric_gains
    assert geo["k_x"] == pytest.approx([0.75, 0.75, 3.0])
    assert geo["k_q"] == pytest.approx([0.42, 0.42, 0.42])


def test_defaults_and_partial_gains():
    m = mission_from_text("name: minimal\n")
    assert m.controller.type == "dq" and m.sim.control_rate_hz == 100.0 and m.link.connect is None
    assert m.failsafes.telemetry_timeout_s == 0.3 and m.failsafes.load_timeout_s == 0.3
    assert m.phases.raise_.height_m == pytest.approx(0.9)  # H = 3 l
    assert m.sim.dt_s == 0.001 and m.sim.attitude_path == "inner_loop"
    assert m.montecarlo.snr_db == 35.0
    # a partial gains mapping overrides only what it names (defaults → file)
    p = mission_from_text("controller:\n  gains:\n    k_pl: {real: [16, 16, 16], dual: [4, 4, 4]}\n")
    assert p.controller.dq_gains["k_pl"] == {"real": [16, 16, 16], "dual": [4, 4, 4]}
    assert p.controller.dq_gains["k_pv"] == m.controller.dq_gains["k_pv"]
    assert p.controller.geometric_gains["k_x"] == pytest.approx([0.75 * 4] * 3)


def test_inline_vehicle_overrides(tmp_path: Path):
    text = "vehicle:\n  file: " + str(REPO / "config/vehicles/paper_table1.yaml") + "\n  m_l_kg: 0.1\n"
    m = mission_from_text(text, str(tmp_path / "m.yaml"), tmp_path)
    assert m.params.m_l_kg == 0.1 and m.vehicle.m_l_kg == 0.1 and m.params.m_v_kg == 0.7


def test_overrides_precedence():
    m = load_mission(MISSIONS / "paper_sim1.yaml")
    o = apply_overrides(m, controller="geometric", connect="udpin://127.0.0.1:14540", backend="mavsdk",
                        rate_hz=250, attitude_path="torque")
    assert o.controller.type == "geometric" and o.link.connect == "udpin://127.0.0.1:14540"
    assert o.link.backend == "mavsdk" and o.sim.control_rate_hz == 250.0 and o.sim.attitude_path == "torque"
    assert m.controller.type == "dq"  # the original is untouched (frozen)
    for kw, field in ((dict(rate_hz=0), "--rate"), (dict(rate_hz=251), "--rate"),
                      (dict(controller="pid"), "--controller"), (dict(connect="tcp:1"), "--connect"),
                      (dict(backend="ros"), "--backend")):
        with pytest.raises(MissionError) as ei:
            apply_overrides(m, **kw)
        assert str(ei.value).startswith(f"<command line>: {field}: ")


def test_error_is_picklable_and_one_line():
    e = MissionError("a.yaml", 3, "x.y", "bad")
    e2 = pickle.loads(pickle.dumps(e))
    assert str(e2) == "a.yaml:3: x.y: bad" and e2.line == 3
    assert str(MissionError("a.yaml", None, "f", "m")) == "a.yaml: f: m"


def test_mission_is_frozen():
    m = mission_from_text("name: x\n")
    with pytest.raises(AttributeError):
        m.name = "y"  # type: ignore[misc]
    assert math.isfinite(m.limits.tilt_max_deg)


def _leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, (*path, i))
    yield path


_JUNK = ["abc", -1, 0, [1, 2], {"a": 1}, None, float("nan"), 1e300, True, "", [[1]], -1e-9]


@pytest.mark.parametrize("source", ["paper_sim1", "delivery", "lemniscate"])
def test_mutated_missions_never_leak_exceptions(source):
    """Replace any one node of a shipped mission by junk: the loader either accepts it or raises
    MissionError (one line), nothing else."""
    import random

    import yaml

    base = yaml.safe_load((MISSIONS / f"{source}.yaml").read_text())
    paths = [p for p in _leaves(base) if p]
    rng = random.Random(1234)
    for _ in range(100):
        data = yaml.safe_load((MISSIONS / f"{source}.yaml").read_text())
        path = rng.choice(paths)
        node = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = rng.choice(_JUNK)
        text = yaml.safe_dump(data)
        try:
            mission_from_text(text, "mutant.yaml", MISSIONS)
        except MissionError as e:
            assert "\n" not in str(e) and str(e).startswith("mutant.yaml")


def test_seed_default_file_and_override():
    assert mission_from_text("name: x\n").sim.seed == 0
    m = mission_from_text("name: x\nsim: {seed: 17}\n")
    assert m.sim.seed == 17
    assert apply_overrides(m, seed=3).sim.seed == 3 and apply_overrides(m).sim.seed == 17
    for bad in (-1, 1.5, "7", True, 2**63):
        with pytest.raises(MissionError) as ei:
            apply_overrides(m, seed=bad)  # type: ignore[arg-type]
        assert str(ei.value).startswith("<command line>: --seed: ")


def test_setup_guard_fields_defaults_and_file():
    d = mission_from_text("name: x\n").phases
    su = d.setup
    assert (su.cable_tol_rel, su.swing_tol_deg, su.noise_k, su.window_s) == (0.1, 10.0, 2.0, 1.0)
    assert d.setup.pos_tol_max_m is None and d.setup.vel_tol_max_m_s is None and d.pull.retries == 2
    assert d.setup.retargets == 3
    m = mission_from_text(
        "name: x\nphases:\n  setup: {cable_tol_rel: 0.05, swing_tol_deg: 5, noise_k: 0, window_s: 2,"
        " pos_tol_max_m: 0.1, vel_tol_max_m_s: 0.3, retargets: 1}\n  pull: {retries: 0}\n"
    ).phases
    su = m.setup
    assert (su.cable_tol_rel, su.swing_tol_deg, su.noise_k, su.window_s) == (0.05, 5.0, 0.0, 2.0)
    assert (su.pos_tol_max_m, su.vel_tol_max_m_s, m.pull.retries, su.retargets) == (0.1, 0.3, 0, 1)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--controller", "pid"], "<command line>: --controller: must be one of dq, geometric"),
        (["simulate", "--attitude-path", "rates"], "<command line>: --attitude-path: must be one of"),
        (["simulate", "--seed", "x"], "<command line>: --seed: must be an integer"),
        (["montecarlo", "--attitude-path", "rates"], "<command line>: --attitude-path: must be one of"),
        (["montecarlo", "--seed", "-2"], "<command line>: --seed: must be an integer"),
    ],
)
def test_cli_overrides_go_through_apply_overrides(argv, needle, capsys):
    """simulate / montecarlo: a bad override is the one line of apply_overrides, exit 2."""
    rc = cli.main([argv[0], str(MISSIONS / "paper_sim1.yaml"), *argv[1:]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"companion {argv[0]}: {needle}"), err


def test_simulate_cli_precedence(tmp_path, capsys):
    """The file says geometric / torque / seed 9; the command line says dq / inner_loop / seed 4."""
    text = (MISSIONS / "paper_sim1.yaml").read_text(encoding="utf-8")
    text = text.replace("  type: dq", "  type: geometric")
    text = text.replace("attitude_path: inner_loop", "attitude_path: torque")
    text = text.replace("  duration_max_s: 40.0", "  duration_max_s: 3.0\n  seed: 9")
    vehicle = REPO / "config" / "vehicles" / "paper_table1.yaml"
    mfile = tmp_path / "m.yaml"
    mfile.write_text(text.replace("../vehicles/paper_table1.yaml", str(vehicle)), encoding="utf-8")
    import json

    out = tmp_path / "file"
    cli.main(["simulate", str(mfile), "--out", str(out), "--no-plots"])
    s = json.loads((out / "summary.json").read_text())
    assert (s["controller"], s["attitude_path"], s["seed"]) == ("geometric", "torque", 9)
    out = tmp_path / "cli"
    cli.main(["simulate", str(mfile), "--out", str(out), "--no-plots", "--controller", "dq",
              "--attitude-path", "inner_loop", "--seed", "4"])
    s = json.loads((out / "summary.json").read_text())
    assert (s["controller"], s["attitude_path"], s["seed"]) == ("dq", "inner_loop", 4)
    capsys.readouterr()


def test_montecarlo_cli_attitude_path_and_seed(tmp_path, capsys):
    """montecarlo: without --attitude-path the study's torque path (not the mission's
    inner_loop); with it, the flag; --seed reaches the study."""
    import json

    base = ["montecarlo", str(MISSIONS / "paper_sim1.yaml"), "--runs", "1", "--controllers", "dq",
            "--workers", "1", "--no-plots", "--no-progress"]
    cli.main([*base, "--out", str(tmp_path / "a")])
    a = json.loads((tmp_path / "a" / "montecarlo.json").read_text())
    assert (a["attitude_path"], a["seed"]) == ("torque", 0)
    cli.main([*base, "--out", str(tmp_path / "b"), "--attitude-path", "inner_loop", "--seed", "6"])
    b = json.loads((tmp_path / "b" / "montecarlo.json").read_text())
    assert (b["attitude_path"], b["seed"]) == ("inner_loop", 6)
    capsys.readouterr()


def test_one_control_rate_link_rate_hz_is_an_alias() -> None:
    """link.rate_hz and sim.control_rate_hz are the same field: either sets it, both must agree."""
    assert mission_from_text("link:\n  rate_hz: 125\n").sim.control_rate_hz == 125.0
    assert mission_from_text("sim:\n  control_rate_hz: 125\n").sim.control_rate_hz == 125.0
    with pytest.raises(MissionError) as ei:
        mission_from_text("sim:\n  control_rate_hz: 100\nlink:\n  rate_hz: 125\n")
    assert ei.value.line == 4 and ei.value.field == "link.rate_hz" and "disagrees" in str(ei.value)


def test_link_url_is_checked_by_the_link_parser() -> None:
    """mission link.connect and --connect use companion.link.url's grammar: what fly would refuse
    (tcpout, a missing port) is refused when the mission is read."""
    from companion.mission.load import apply_overrides

    with pytest.raises(MissionError) as ei:
        mission_from_text("link:\n  connect: tcpout://127.0.0.1:5760\n")
    assert ei.value.field == "link.connect" and ei.value.line == 2 and "tcpout" in str(ei.value)
    with pytest.raises(MissionError, match="--connect"):
        apply_overrides(mission_from_text("name: m\n"), connect="udpout://127.0.0.1")
    ok = mission_from_text("link:\n  connect: udpout://127.0.0.1:14540\n")
    assert ok.link.connect == "udpout://127.0.0.1:14540"


def test_controller_estimation_and_preview_reach_the_controllers():
    from companion.control.estimation import IntegralController
    from companion.control.preview import PreviewController
    from companion.flight.step import build_machine

    base = "name: t\ncontroller: {type: %s%s}\n"
    for kind in ("dq", "geometric"):
        default = build_machine(mission_from_text(base % (kind, "")))
        assert isinstance(default.controllers.pose, IntegralController)  # estimation on by default
        assert isinstance(default.controllers.load, IntegralController)
        assert not isinstance(default.controllers.load.inner, PreviewController)  # preview opt-in
        off = build_machine(mission_from_text(base % (kind, ", estimation: false")))
        assert not isinstance(off.controllers.load, IntegralController | PreviewController)  # paper-faithful
        both_text = base % (kind, ", estimation: {ki_ratio: 0.2}, preview: {horizon_s: 0.5}")
        both = build_machine(mission_from_text(both_text))
        assert isinstance(both.controllers.load, IntegralController)
        assert both.controllers.load.options.ki_ratio == 0.2
        inner = both.controllers.load.inner
        assert isinstance(inner, PreviewController) and inner.horizon_s == 0.5


@pytest.mark.parametrize(
    "section,field",
    [
        ("estimation: {ki_ratio: 2}", "controller.estimation"),
        ("estimation: {ki: 0.1}", "controller.estimation.ki"),
        ("estimation: maybe", "controller.estimation"),
        ("preview: {horizon_s: -1}", "controller.preview"),
        ("preview: {window: 1}", "controller.preview.window"),
    ],
)
def test_bad_controller_switches_name_their_field(section: str, field: str):
    with pytest.raises(MissionError) as ei:
        mission_from_text(f"name: t\ncontroller:\n  {section}\n")
    err = ei.value
    assert err.field is not None and err.field.startswith(field) and err.line == 3, str(err)


def test_track_error_limit_default_and_file():
    assert mission_from_text("name: t\n").limits.track_error_max_m == 0.25
    m = mission_from_text("name: t\nlimits: {track_error_max_m: 0.1, track_error_dwell_s: 0.5}\n")
    assert (m.limits.track_error_max_m, m.limits.track_error_dwell_s) == (0.1, 0.5)
