"""companion.offline.simulate: the closed loop (with small stand-in mode machines over the real plant)
and `simulate` on the shipped missions."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import REPO

from companion.flight.mode_state import Transition
from companion.flight.modes import ModeStep
from companion.flight.step import StepOutput
from companion.link.boundary import ThrustMapper, attitude_target_from_command
from companion.logs.rows import COLUMNS
from companion.logs.runlog import CSV_NAME, SUMMARY_NAME, RunLog
from companion.mission.load import mission_from_text
from companion.model.state import CargoState, Command, Reference
from companion.offline.closed_loop import SimulationError, TorqueActuator
from companion.offline.loop import run_loop
from companion.offline.measure import MeasurementNoise, add_noise, cargo_state_from_plant
from sitl_sim.plant.params import load_vehicle
from sitl_sim.plant.physics import Plant

MISSIONS = REPO / "config" / "missions"


# ------------------------------------------------------------------ stand-ins (tests only)
_MAPPER = ThrustMapper(0.7, 0.5)


@dataclass
class _HoverMachine:
    """Stand-in mission step: a PD altitude hold of the hanging load, 'Hold' then 'Track' after
    `switch_s`, done at `done_s` (or never); its setpoint through the real boundary."""

    mass_kg: float
    switch_s: float = 0.5
    done_s: float | None = 1.0
    fail_at_s: float | None = None
    transitions: list[Transition] = field(default_factory=list)
    mode: str = "Hold"

    def step(self, s: CargoState) -> StepOutput:
        if self.fail_at_s is not None and s.t_s >= self.fail_at_s:
            raise RuntimeError("stand-in failure")
        new: tuple[Transition, ...] = ()
        if self.mode == "Hold" and s.t_s >= self.switch_s - 1e-9:
            new = (Transition(s.t_s, "Hold", "Track", "timer"),)
            self.mode = "Track"
        ref = Reference(t_s=s.t_s, pos_enu_m=(0.0, 0.0, 1.0))
        f = self.mass_kg * 9.81 + 2.0 * (1.0 - s.load_pos_enu_m[2]) - 1.5 * s.load_vel_enu_m_s[2]
        cmd = Command(quat_wxyz=(1.0, 0.0, 0.0, 0.0), thrust_n=f)
        done = self.done_s is not None and s.t_s >= self.done_s - 1e-9
        ms = ModeStep(s.t_s, self.mode, ref, cmd, done, False, "done" if done else "")
        return StepOutput(ms, attitude_target_from_command(cmd, _MAPPER), new)


def _plant(dt: float = 0.002) -> Plant:
    params = load_vehicle()
    plant = Plant(params, dt, np.random.default_rng(0))
    plant.set_state(uav_pos_enu_m=(0.0, 0.0, 1.0 + params.cable_length_m), load_pos_enu_m=(0.0, 0.0, 1.0))
    return plant


def _loop(machine: Any, plant: Plant, runlog: RunLog | None = None, max_time_s: float = 5.0):
    return run_loop(machine, TorqueActuator(plant, plant.dt_s), lambda: cargo_state_from_plant(plant.state),
                    control_dt_s=0.01, max_time_s=max_time_s, runlog=runlog)


def test_run_loop_forwards_transitions_and_stops_when_done(tmp_path: Path) -> None:
    plant = _plant()
    m = _HoverMachine(plant.params.m_total_kg)
    with RunLog(tmp_path) as rl:
        out = _loop(m, plant, rl)
        rl.close(rl.summarize(completed=out.completed, reason=out.reason))
    assert out.completed and out.reason == "done"
    assert [(round(t.t_s, 2), t.from_mode, t.to_mode) for t in out.transitions] == [(0.5, "Hold", "Track")]
    ts = [r["t_s"] for r in out.rows]
    assert len(ts) == 101 and ts[0] == 0.0 and ts[-1] == pytest.approx(1.0)
    assert np.allclose(np.diff(ts), 0.01)
    s = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert [p["mode"] for p in s["phases"]] == ["Hold", "Track"]
    # hovering the hanging load: it stays at its reference height
    assert s["track"]["load_pos_err_max_m"] < 1e-3


def test_run_loop_timeout_is_not_completed() -> None:
    plant = _plant()
    out = _loop(_HoverMachine(plant.params.m_total_kg, done_s=None), plant, max_time_s=0.3)
    assert not out.completed and out.reason.startswith("timeout")
    assert len(out.rows) == 31


def test_run_loop_detects_divergence() -> None:
    plant = _plant()

    def measure() -> CargoState:
        s = cargo_state_from_plant(plant.state)
        if s.t_s > 0.205:  # a state estimate gone bad
            return CargoState(s.t_s, (float("nan"), 0.0, 1.3), s.uav_vel_enu_m_s, s.uav_quat_wxyz,
                              s.uav_omega_flu_rad_s, s.load_pos_enu_m, s.load_vel_enu_m_s)
        return s

    m = _HoverMachine(plant.params.m_total_kg, done_s=None)
    out = run_loop(m, TorqueActuator(plant, plant.dt_s), measure, control_dt_s=0.01, max_time_s=5.0)
    assert not out.completed and out.reason.startswith("diverged: non-finite state at t=0.21")
    assert len(out.rows) == 21


def test_stop_request_ends_the_run_at_a_step_boundary() -> None:
    plant = _plant()
    m = _HoverMachine(plant.params.m_total_kg, done_s=None)
    out = run_loop(m, TorqueActuator(plant, plant.dt_s), lambda: cargo_state_from_plant(plant.state),
                   control_dt_s=0.01, max_time_s=5.0,
                   stop_request=lambda: "interrupted" if plant.t_s > 0.305 else None)
    assert not out.completed and out.reason == "interrupted"
    assert len(out.rows) == 31 and out.rows[-1]["t_s"] == pytest.approx(0.30)


def test_exception_mid_run_leaves_closed_csv_and_incomplete_summary(tmp_path: Path) -> None:
    plant = _plant()
    m = _HoverMachine(plant.params.m_total_kg, done_s=None, fail_at_s=0.25)
    with pytest.raises(RuntimeError, match="stand-in failure"), RunLog(tmp_path) as rl:
        _loop(m, plant, rl)
    with open(tmp_path / CSV_NAME, newline="") as fh:
        lines = list(csv.reader(fh))
    assert lines[0] == COLUMNS and len(lines) == 1 + 25
    s = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert s["completed"] is False and "stand-in failure" in s["reason"]


def test_measurement_noise_is_seeded_and_sized() -> None:
    s = cargo_state_from_plant(_plant().state)
    noise = MeasurementNoise(pos_m=0.01, att_rad=0.01)
    a = [add_noise(s, noise, np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(1)
    d = np.array([np.subtract(add_noise(s, noise, rng).load_pos_enu_m, s.load_pos_enu_m)
                  for _ in range(2000)])
    assert d.std() == pytest.approx(0.01, rel=0.1)
    q = add_noise(s, noise, rng).uav_quat_wxyz
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert add_noise(s, MeasurementNoise(), rng) is s


def test_bad_attitude_path_is_rejected() -> None:
    from companion.offline.simulate import simulate

    with pytest.raises(SimulationError, match="attitude_path"):
        simulate(mission_from_text("name: m\n"), "dq", attitude_path="wrench")


# ------------------------------------------------------------------ simulate on the shipped missions
CONTRACT_KEYS = {"completed", "controller", "phases", "lift_time_s", "track", "setup_time_s", "pull_time_s",
                 "seed", "mission", "wall_time_s", "real_time_factor"}
TRACK_KEYS = {"load_pos_err_max_m", "load_pos_err_rms_m", "cable_dir_err_max_deg", "swing_angle_max_deg"}


class _InterruptAt:
    """A plant disturbance (zero force) that raises `exc` once the plant clock passes t_s — a
    Ctrl-C or a crash in the middle of a run, on the simulator's own clock."""

    def __init__(self, t_s: float, exc: BaseException) -> None:
        self.t_s, self.exc = t_s, exc

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator):
        from sitl_sim.plant.disturbance import ZERO_SAMPLE

        if t_s >= self.t_s:
            raise self.exc
        return ZERO_SAMPLE


def test_simulate_is_deterministic_and_writes_the_contract(sim1, tmp_path: Path) -> None:
    from companion.offline.simulate import simulate

    a = simulate(sim1, "dq", seed=3, out_dir=tmp_path / "a", plots=False, max_time_s=6.0,
                 measurement_noise=MeasurementNoise(pos_m=0.002, vel_m_s=0.01))
    b = simulate(sim1, "dq", seed=3, out_dir=tmp_path / "b", plots=False, max_time_s=6.0,
                 measurement_noise=MeasurementNoise(pos_m=0.002, vel_m_s=0.01))
    c = simulate(sim1, "dq", seed=4, out_dir=None, max_time_s=6.0,
                 measurement_noise=MeasurementNoise(pos_m=0.002, vel_m_s=0.01))
    strip = {"wall_time_s", "real_time_factor"}
    sa = {k: v for k, v in a.summary.items() if k not in strip}
    sb = {k: v for k, v in b.summary.items() if k not in strip}
    assert sa == sb
    assert (tmp_path / "a" / CSV_NAME).read_bytes() == (tmp_path / "b" / CSV_NAME).read_bytes()
    assert [r["load_pos_enu_m_x"] for r in a.rows] != [r["load_pos_enu_m_x"] for r in c.rows]
    on_disk = json.loads((tmp_path / "a" / SUMMARY_NAME).read_text())
    assert set(on_disk) >= CONTRACT_KEYS
    assert set(on_disk["track"]) >= TRACK_KEYS
    assert on_disk["controller"] == "dq" and on_disk["mission"] == "paper_sim1" and on_disk["seed"] == 3
    assert on_disk["phases"][0]["mode"] == "Setup" and on_disk["phases"][0]["start_s"] == 0.0
    assert all({"mode", "start_s", "end_s", "reason"} == set(p) for p in on_disk["phases"])
    # rows at the control rate
    ts = np.array([r["t_s"] for r in a.rows])
    assert np.allclose(np.diff(ts), 1.0 / sim1.sim.control_rate_hz, atol=1e-9)


@pytest.mark.parametrize("exc,reason", [(KeyboardInterrupt(), "interrupted"),
                                        (RuntimeError("plant exploded"), "plant exploded")])
def test_interrupt_or_crash_leaves_closed_csv_and_incomplete_summary(sim1, tmp_path: Path, exc,
                                                                     reason) -> None:
    from companion.offline.simulate import simulate

    with pytest.raises(type(exc)):
        simulate(sim1, "dq", seed=0, out_dir=tmp_path, disturbance=_InterruptAt(1.0005, exc), plots=False)
    with open(tmp_path / CSV_NAME, newline="") as fh:
        lines = list(csv.reader(fh))
    assert lines[0] == COLUMNS
    assert len(lines) == 1 + 101  # t = 0.00 .. 1.00 logged; the step after 1.00 raised
    assert all(len(r) == len(COLUMNS) for r in lines)
    s = json.loads((tmp_path / SUMMARY_NAME).read_text())
    assert s["completed"] is False and reason in s["reason"]
    assert s["phases"] and s["phases"][-1]["mode"] == "Setup"


def test_torque_path_runs_the_same_mode_code(sim1) -> None:
    from companion.offline.simulate import simulate

    r = simulate(sim1, "dq", seed=0, attitude_path="torque", out_dir=None, max_time_s=3.0)
    assert r.summary["attitude_path"] == "torque"
    assert r.rows[-1]["t_s"] == pytest.approx(3.0)
    # the UAV took off and climbed towards the Setup target
    assert r.rows[-1]["uav_pos_enu_m_z"] > 0.1


@pytest.mark.parametrize("controller", ["dq", "geometric"])
def test_paper_sim1_passes_setup_pull_raise_track_in_order(sim1, controller: str) -> None:
    from companion.offline.simulate import simulate

    r = simulate(sim1, controller, seed=0, out_dir=None)
    modes = [p["mode"] for p in r.summary["phases"]]
    assert modes[:4] == ["Setup", "Pull", "Raise", "Track"], r.summary["phases"]
    assert r.completed, r.summary["reason"]
    assert r.summary["lift_time_s"] is not None


def test_simulate_draws_the_three_figures(sim1, tmp_path: Path) -> None:
    from companion.logs.plots import PlotError, plot_run
    from companion.offline.simulate import simulate

    r = simulate(sim1, "dq", seed=0, out_dir=tmp_path, max_time_s=4.0)
    assert sorted(p.name for p in r.figures) == ["drone_state.png", "errors.png", "load_state.png"]
    for p in r.figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(PlotError, match=r"no run\.csv"):
        plot_run(tmp_path / "nothing-here")


def test_cli_simulate_prints_transitions_and_exits_0(tmp_path: Path, capsys) -> None:
    from companion.cli import main

    rc = main(["simulate", str(MISSIONS / "paper_sim1.yaml"), "--out", str(tmp_path / "run"), "--no-plots",
               "--attitude-path", "torque"])
    out = capsys.readouterr().out
    assert rc == 0, out
    for mode in ("Setup", "Pull", "Raise", "Track"):
        assert mode in out
    assert "load position error max" in out
    s = json.loads((tmp_path / "run" / SUMMARY_NAME).read_text())
    assert s["completed"] is True and s["attitude_path"] == "torque"
    assert not list((tmp_path / "run").glob("*.png"))


@pytest.mark.parametrize("args,needle", [
    (["missing.yaml"], "no such mission file"),
    (["{bad}", "--seed", "1"], "phases.raise.profile"),
])
def test_cli_simulate_bad_input_is_one_line_exit_2(tmp_path: Path, capsys, args, needle) -> None:
    from companion.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nphases:\n  raise:\n    profile: sine\n")
    args = [str(bad) if a == "{bad}" else str(tmp_path / a) if a.endswith(".yaml") else a for a in args]
    rc = main(["simulate", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_sigterm_mid_run_closes_the_log(tmp_path: Path) -> None:
    import contextlib
    import os
    import signal
    import subprocess
    import sys
    import time

    mission = tmp_path / "long.yaml"
    mission.write_text("name: long\nphases:\n  hold:\n    duration_s: 500\nsim:\n  duration_max_s: 1000\n")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "companion.cli", "simulate", str(mission), "--out", str(out), "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def logged_t() -> float:
        try:
            lines = (out / CSV_NAME).read_text().splitlines()
        except OSError:
            return -1.0
        # the last line may be partial: take the one before it
        return float(lines[-2].split(",")[0]) if len(lines) > 2 else -1.0

    try:
        # wait (bounded) until the run is well into the mission: rows on disk past t = 15 s (Hold),
        # judged on the run's own clock (the logged t_s); between looks, wait on the process
        # itself, so an early exit ends the wait at once. The bound only catches a hang.
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline and logged_t() < 15.0:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.05)
                break
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    s = json.loads((out / SUMMARY_NAME).read_text())
    assert s["completed"] is False and s["reason"] == "interrupted"
    assert s["phases"][-1]["mode"] == "Hold"
    with open(out / CSV_NAME, newline="") as fh:
        rows = list(csv.reader(fh))
    assert all(len(r) == len(COLUMNS) for r in rows)
    assert len(rows) - 1 == s["rows"]


def test_diverged_reason_decides_at_the_limits() -> None:
    import math

    from companion.offline.measure import DIVERGED_DIST_M, DIVERGED_SPEED_M_S, diverged_reason

    zero = (0.0, 0.0, 0.0)

    def s(pos: tuple[float, float, float], vel: tuple[float, float, float]) -> CargoState:
        return CargoState(0.0, pos, vel, (1.0, 0.0, 0.0, 0.0), zero, zero, zero)

    d, v = DIVERGED_DIST_M, DIVERGED_SPEED_M_S
    beyond_d, beyond_v = math.nextafter(d, math.inf), math.nextafter(v, math.inf)
    assert diverged_reason(s((d, -d, d), (v, -v, -v))) is None  # at the limits: not diverged
    for i in range(3):
        p = [0.0, 0.0, 0.0]
        p[i] = -beyond_d if i == 1 else beyond_d
        assert diverged_reason(s((p[0], p[1], p[2]), zero)) == "diverged: UAV more than 1000 m away"
        w = [0.0, 0.0, 0.0]
        w[i] = -beyond_v if i == 2 else beyond_v
        assert diverged_reason(s((0.0, 0.0, 0.0), (w[0], w[1], w[2]))) == "diverged: UAV faster than 200 m/s"
    assert diverged_reason(s((0.0, math.inf, 0.0), (0.0, 0.0, 0.0))) == "diverged: non-finite state"
