"""`companion fly` / `companion plot` command lines: bad input is one line (exit 2), no traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import REPO

from companion.cli import main

SIM1 = str(REPO / "config" / "missions" / "paper_sim1.yaml")
BAD = sorted((REPO / "tests" / "bad_missions").glob("*.yaml"))


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--rate", "0"], "--rate"),
        (["--rate", "300"], "--rate"),
        (["--rate", "130"], "whole-millisecond"),  # lockstep bundled simulator: 1000/130 ms is not whole
        (["--connect", "udp://127.0.0.1:14540"], "--connect"),
        (["--connect", "udpout://127.0.0.1"], "--connect"),
        (["--connect", "serial://"], "--connect"),
    ],
)
def test_bad_arguments_one_line(capsys, argv, needle):
    assert main(["fly", SIM1, *argv]) == 2
    assert needle in one_line_error(capsys)


def test_missing_mission_one_line(capsys, tmp_path):
    assert main(["fly", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml" in one_line_error(capsys)


@pytest.mark.skipif(not BAD, reason="the malformed-mission corpus is not there")
def test_malformed_missions_one_line_each(capsys):
    for path in BAD:
        assert main(["fly", str(path)]) == 2, path
        err = one_line_error(capsys)
        assert path.name in err, err


def test_fly_then_plot(capsys, tmp_path):
    out = tmp_path / "run"
    assert main(["fly", SIM1, "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "Setup -> Pull" in stdout and "completed:" in stdout
    assert json.loads((out / "summary.json").read_text())["completed"] is True
    assert main(["plot", str(out)]) == 0
    pngs = [Path(p) for p in capsys.readouterr().out.split()]
    assert pngs and all(p.suffix == ".png" and p.stat().st_size > 1000 for p in pngs)


def test_plot_bad_run_dir_one_line(capsys, tmp_path):
    assert main(["plot", str(tmp_path)]) == 2
    one_line_error(capsys)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--backend", "ardupilot"], "<command line>: --backend: must be one of pymavlink, mavsdk"),
        (["--rate", "fast"], "<command line>: --rate: must be between 1 and 250 Hz"),
        (["--seed", "x"], "<command line>: --seed: must be an integer"),
        (["--seed", "-1"], "<command line>: --seed: must be an integer"),
    ],
)
def test_bad_flags_through_apply_overrides_one_line(capsys, argv, needle):
    assert main(["fly", SIM1, *argv]) == 2
    err = one_line_error(capsys)
    assert err.startswith("companion fly: ") and needle in err, err


def _fly_args(*argv: str):
    import argparse

    from companion.commands import fly

    parser = argparse.ArgumentParser()
    fly.configure(parser)
    return parser.parse_args([SIM1, *argv])


def test_precedence_defaults_file_cli(tmp_path):
    """defaults → file → command line, for every flag fly routes through apply_overrides."""
    from companion.commands.fly import resolve
    from companion.mission.load import load_mission, mission_from_text

    base = load_mission(SIM1)
    s = resolve(_fly_args(), base)
    assert isinstance(s, dict)
    assert (s["connect"], s["backend"], s["rate_hz"], s["real_hardware"], s["seed"]) == (
        None, "pymavlink", 100.0, False, 0
    )
    text = (REPO / "config" / "missions" / "paper_sim1.yaml").read_text()
    text = text.replace("  rate_hz: 100", "  rate_hz: 125\n  connect: udpout://127.0.0.1:14600")
    text = text.replace("  control_rate_hz: 100", "  control_rate_hz: 125")  # one rate, two keys
    text = text.replace("  duration_max_s: 40.0", "  duration_max_s: 40.0\n  seed: 11")
    filed = mission_from_text(text, str(tmp_path / "m.yaml"), REPO / "config" / "missions")
    s = resolve(_fly_args(), filed)
    assert isinstance(s, dict)
    assert (s["connect"], s["rate_hz"], s["seed"]) == ("udpout://127.0.0.1:14600", 125.0, 11)
    s = resolve(
        _fly_args("--connect", "udpin://127.0.0.1:14550", "--rate", "200", "--backend", "mavsdk",
                  "--seed", "5", "--real-hardware"),
        filed,
    )
    assert isinstance(s, dict)
    assert (s["connect"], s["backend"], s["rate_hz"], s["real_hardware"], s["seed"]) == (
        "udpin://127.0.0.1:14550", "mavsdk", 200.0, True, 5
    )
    # the mission handed on carries the overrides
    m = s["mission"]
    assert (m.link.connect, m.sim.control_rate_hz, m.link.backend, m.sim.seed) == (
        "udpin://127.0.0.1:14550", 200.0, "mavsdk", 5)


def test_fly_hands_the_overridden_mission_to_the_app(monkeypatch, capsys, tmp_path):
    """`--seed` reaches the app inside the mission (sim.seed: the bundled simulator's seed)."""
    import types

    import companion.app.run

    seen = {}

    async def fake_run_fly(mission, **kw):
        seen["mission"], seen["kw"] = mission, kw
        return types.SimpleNamespace(summary={}, stats={}, completed=True, reason="fake", exit_code=0,
                                     out_dir=kw["out_dir"])

    monkeypatch.setattr(companion.app.run, "run_fly", fake_run_fly)
    assert main(["fly", SIM1, "--seed", "42", "--rate", "125", "--out", str(tmp_path)]) == 0
    assert seen["mission"].sim.seed == 42 and seen["mission"].sim.control_rate_hz == 125.0
    assert seen["kw"]["rate_hz"] == 125.0 and seen["kw"]["connect"] is None
    assert "completed: fake" in capsys.readouterr().out
