"""`companion fly` / `companion plot` command lines: bad input is one line (exit 2), no traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.cli import main

ROOT = Path(__file__).resolve().parent.parent
SIM1 = str(ROOT / "config" / "missions" / "paper_sim1.yaml")
BAD = sorted((ROOT / "tests" / "bad_missions").glob("*.yaml"))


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
