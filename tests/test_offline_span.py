"""The compiled spans of the offline loop (companion.offline.span) fly the Python step's
flight to the last bit: every mission, both load laws, both attitude paths, with and without
spans — the rows (every number, mode, target and debug value), the transitions and the summary
equal; run.csv byte for byte; and the spans do fly most of the steps where they apply."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from companion.logs.columns import ROW_NUMBERS, RunColumns
from companion.mission.load import load_mission
from companion.model.state import CargoState, Command, Reference
from companion.offline import span as span_mod
from companion.offline.simulate import simulate

MISSIONS = sorted((Path(__file__).resolve().parent.parent / "config" / "missions").glob("*.yaml"))
SIM1 = next(p for p in MISSIONS if p.name == "paper_sim1.yaml")


def _span_steps(monkeypatch: pytest.MonkeyPatch) -> list[span_mod.CompiledSpans | None]:
    """Every CompiledSpans the runs build (to read how many steps they flew)."""
    made: list[span_mod.CompiledSpans | None] = []
    real = span_mod.CompiledSpans.for_loop.__func__  # type: ignore[attr-defined]

    def for_loop(cls, built, block=256):  # type: ignore[no-untyped-def]
        made.append(real(cls, built, block))
        return made[-1]

    monkeypatch.setattr(span_mod.CompiledSpans, "for_loop", classmethod(for_loop))
    return made


def _same_run(a, b) -> None:  # type: ignore[no-untyped-def]
    ca, cb = a.columns, b.columns
    fa, fb = ca.floats(), cb.floats()
    assert fa.shape == fb.shape
    assert np.array_equal(fa, fb, equal_nan=True)
    assert ca.modes == cb.modes and ca.targets == cb.targets
    assert ca.debugs == cb.debugs
    types = [[list(map(type, d.values())) for d in c.debugs] for c in (ca, cb)]
    assert types[0] == types[1]
    assert a.transitions == b.transitions
    sa = {k: v for k, v in a.summary.items() if k not in ("wall_time_s", "real_time_factor")}
    sb = {k: v for k, v in b.summary.items() if k not in ("wall_time_s", "real_time_factor")}
    assert sa == sb


@pytest.mark.parametrize("path", ["inner_loop", "torque"])
@pytest.mark.parametrize("controller", ["dq", "geometric"])
@pytest.mark.parametrize("mission_path", MISSIONS, ids=[p.stem for p in MISSIONS])
def test_spans_fly_the_python_steps_flight(mission_path: Path, controller: str, path: str,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    mission = load_mission(mission_path)
    slow = simulate(mission, controller, attitude_path=path, spans=False)
    made = _span_steps(monkeypatch)
    fast = simulate(mission, controller, attitude_path=path)
    _same_run(slow, fast)
    # spans fly Setup's move and the taut modes on the paper's and waypoint trajectories, not the
    # paths (circle, lemniscate) nor a law behind the preview wrapper (paper_sim1_preview: Setup only)
    sp = made[-1]
    assert sp is not None and sp.steps > 0
    if mission_path.stem in ("paper_sim1", "paper_sim1_smoothed"):
        assert sp.steps > 0.9 * len(fast.columns)
    if mission_path.stem == "delivery":
        assert sp.steps > 0.7 * len(fast.columns)


def test_a_run_log_writes_the_same_bytes_with_spans(tmp_path: Path) -> None:
    mission = load_mission(SIM1)
    for path in ("inner_loop", "torque"):
        py, sp = tmp_path / f"{path}-py", tmp_path / f"{path}-span"
        a = simulate(mission, "dq", attitude_path=path, spans=False, out_dir=py, plots=False)
        b = simulate(mission, "dq", attitude_path=path, out_dir=sp, plots=False)
        assert a.columns.modes == b.columns.modes
        assert (py / "run.csv").read_bytes() == (sp / "run.csv").read_bytes()


def test_spans_stop_where_the_python_guards_act(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tight track-error limit aborts mid-Track, and a heavier plant than the controller's
    model sags and slackens: the spans hand those steps to Python, and the flights are the same."""
    mission = load_mission(SIM1)
    tight = dataclasses.replace(mission, limits=dataclasses.replace(mission.limits, track_error_max_m=0.02))
    heavy = dataclasses.replace(mission.vehicle, m_l_kg=mission.vehicle.m_l_kg * 1.5)
    for m, plant in ((tight, None), (mission, heavy)):
        for path in ("inner_loop", "torque"):
            slow = simulate(m, "dq", attitude_path=path, plant_params=plant, spans=False)
            made = _span_steps(monkeypatch)
            fast = simulate(m, "dq", attitude_path=path, plant_params=plant)
            _same_run(slow, fast)
            assert made[-1] is not None and made[-1].steps > 0
    aborted = simulate(tight, "dq", attitude_path="torque")
    assert not aborted.summary["completed"] and "error" in aborted.summary["reason"]


@pytest.mark.parametrize("model", ["ou", "constant", "white"])
@pytest.mark.parametrize("path", ["inner_loop", "torque"])
def test_a_disturbance_read_ahead_flies_in_spans_and_one_that_cannot_flies_in_python(
        model: str, path: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Monte Carlo's Ornstein-Uhlenbeck and constant disturbances are read ahead by the spans
    (the same flight); its held white noise draws in Python as it goes: no span steps."""
    from companion.offline.montecarlo.draws import make_disturbance

    mission = load_mission(SIM1)
    runs = []
    made = _span_steps(monkeypatch)
    for spans in (False, True):
        dist = make_disturbance(model, 0.1, 0.002, 0.5, 0.01, np.random.default_rng(7))
        runs.append(simulate(mission, "geometric", attitude_path=path, disturbance=dist, seed=3, spans=spans))
    _same_run(*runs)
    sp = made[-1]
    assert sp is not None
    assert (sp.steps > 0.6 * len(runs[1].columns)) if model != "white" else sp.steps == 0


def test_a_noisy_measurement_flies_without_spans(monkeypatch: pytest.MonkeyPatch) -> None:
    from companion.offline.measure import MeasurementNoise

    made = _span_steps(monkeypatch)
    simulate(load_mission(SIM1), "dq", attitude_path="torque",
             measurement_noise=MeasurementNoise(pos_m=0.001), max_time_s=1.0)
    assert made == []  # not even built


def test_the_ou_read_ahead_hands_out_the_values_of_sample_block() -> None:
    from companion.offline.montecarlo.draws import OUDisturbance

    a = OUDisturbance(0.1, 0.002, 0.5, np.random.default_rng(1))
    b = OUDisturbance(0.1, 0.002, 0.5, np.random.default_rng(1))
    got, want = [], []
    rng = np.random.default_rng(0)
    for k in (10, 2560, 7, 3000, 10, 513):
        want.append(a.sample_block(0.0, 0.001, k, rng))
    for k in (10, 2560, 7, 3000, 10, 513):
        left = k
        while left:
            ahead = b.peek_block(0.001, left)
            used = min(len(ahead), left, 37)  # read ahead, use part of it
            got.append(ahead[:used].copy())
            b.skip(used)
            left -= used
    assert np.array_equal(np.concatenate(want), np.concatenate(got))
    with pytest.raises(ValueError):
        b.skip(10**6)


def test_a_study_with_spans_is_the_study_without(tmp_path: Path) -> None:
    import json

    from companion.offline.montecarlo import RUNS_JSONL, montecarlo

    mission = load_mission(SIM1)
    runs = []
    for spans in (False, True):
        out = tmp_path / str(spans)
        montecarlo(mission, runs=6, seed=4, workers=1, out_dir=out, plots=False, sim_kwargs={"spans": spans})
        lines = [json.loads(ln) for ln in (out / RUNS_JSONL).read_text().splitlines() if ln.strip()]
        for r in lines:
            for c in ("dq", "geometric"):
                if isinstance(r.get(c), dict):
                    r[c].pop("wall_s")
        runs.append([r for r in lines if "study" not in r])
    assert len(runs[0]) == 6 and runs[0] == runs[1]


def test_a_stop_request_ends_a_run_flown_in_spans_within_a_block() -> None:
    """The loop asks `stop_request` before every Python step and every span: a stop asked in
    Track (flown in spans) ends the run at most one block of 256 steps later."""
    from companion.offline.closed_loop import build_closed_loop, run_generators
    from companion.offline.loop import run_loop
    from companion.offline.measure import cargo_state_from_kinematics
    from companion.offline.span import CompiledSpans

    mission = load_mission(SIM1)
    built = build_closed_loop(mission, controller="dq", plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path="torque")
    spans = CompiledSpans.for_loop(built)
    assert spans is not None
    plant = built.plant

    def stop() -> str | None:
        return "stop asked" if plant.t_s > 8.0 else None

    out = run_loop(built.stepper, built.actuator, lambda: cargo_state_from_kinematics(plant.kinematics),
                   control_dt_s=built.control_dt_s, max_time_s=40.0, stop_request=stop, spans=spans)
    assert out.reason == "stop asked" and not out.completed
    assert out.columns.modes[-1] == "Track" and spans.steps > 0
    assert 8.0 < plant.t_s <= 8.0 + 256 * built.control_dt_s + 1e-9


def _row_objects(r: list[float], keys: tuple[str, ...],
                 d: list[float]) -> tuple[CargoState, Reference, Command]:
    s = CargoState(r[0], tuple(r[1:4]), tuple(r[4:7]), tuple(r[7:11]), tuple(r[11:14]), tuple(r[14:17]),
                   tuple(r[17:20]))
    ref = Reference(r[0], tuple(r[20:23]), tuple(r[23:26]), tuple(r[26:29]), tuple(r[29:32]), (0.0,) * 3,
                    r[32], 0.0, "load")
    cmd = Command(tuple(r[33:37]), r[37], tuple(r[38:41]), tuple(r[41:44]), dict(zip(keys, d)))
    return s, ref, cmd


def test_a_block_of_rows_is_the_rows_of_its_appends() -> None:
    """Blocks between rows appended one by one, read whole, in ranges across their edges and
    derived a part at a time (as the run log does), are the rows of the appends alone."""
    rng = np.random.default_rng(3)
    one, mixed = RunColumns(), RunColumns()
    nums = rng.normal(size=(23, ROW_NUMBERS))
    keys = ("a", "b")
    dbg = rng.normal(size=(23, 2))
    for r, d in zip(nums.tolist(), dbg.tolist(), strict=True):
        one.append(r[0], "Track", *_row_objects(r, keys, d))
    # rows 0-2 one by one, 3-9 a block, 10 alone, 11-16 and 17-19 two blocks, 20-22 one by one
    for a, b, block in ((0, 3, False), (3, 10, True), (10, 11, False), (11, 17, True), (17, 20, True),
                        (20, 23, False)):
        if block:
            buf = nums[a:b].copy()
            mixed.append_block("Track", "load", buf, keys, dbg[a:b])
            buf[:] = 0.0  # the caller reuses its array: the rows must have been copied
        else:
            for r, d in zip(nums[a:b].tolist(), dbg[a:b].tolist(), strict=True):
                mixed.append(r[0], "Track", *_row_objects(r, keys, d))
        mixed.floats()  # derived a part at a time
    assert np.array_equal(one.floats(), mixed.floats())
    for a, b in ((0, 23), (2, 4), (3, 10), (9, 12), (5, 21), (16, 18), (21, 23), (22, 23)):
        assert np.array_equal(one.raw(a, b), mixed.raw(a, b))
    assert one.modes == mixed.modes and one.targets == mixed.targets and one.debugs == mixed.debugs
    assert one.as_dicts() == mixed.as_dicts()
    kept = RunColumns(keep_mode="Track")
    kept.append_block("Raise", "load", nums, keys, dbg)
    assert len(kept) == 0
