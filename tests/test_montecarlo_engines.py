"""Monte Carlo engines, the resume store, sweeps and the command's install-facing paths: the Dask
engine gives the process pool's per-run results bit for bit (also when a worker is lost), an
interrupted study resumes without redoing finished runs, sweep grids compare points on the same
draws, and the progress bar / missing-extra / missing-matplotlib paths run for real."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import pytest
from helpers import SIM1

from companion.offline.montecarlo import (
    MONTECARLO_JSON,
    RUNS_JSONL,
    SWEEP_JSON,
    DaskEngine,
    MonteCarloError,
    check_scheduler,
    engines,
    montecarlo,
    parse_sweep,
    sweep_study,
)
from companion.offline.montecarlo.engines import PoolEngine, task_chunks
from companion.offline.montecarlo.store import decode, encode
from companion.offline.montecarlo.study import PLOTS_EXTRA
from companion.offline.montecarlo.sweep import mission_variant

MISSION = SIM1


def _per_run(res: dict) -> list[dict]:
    """The per-run results without their wall-clock times."""
    return [{k: ({kk: vv for kk, vv in v.items() if kk != "wall_s"} if isinstance(v, dict) else v)
             for k, v in r.items()} for r in res["runs_detail"]]


def _same_study(a: dict, b: dict) -> None:
    assert _per_run(a) == _per_run(b)
    for key in ("per_controller", "series", "paired"):
        assert a[key] == b[key], key


# ---------------------------------------------------------------------------------------------
# Dask


def test_dask_local_cluster_matches_the_process_pool(sim1) -> None:
    pytest.importorskip("distributed")
    pool = montecarlo(sim1, runs=4, controllers=("dq", "geometric"), seed=21, workers=2, plots=False)
    dask = montecarlo(sim1, runs=4, controllers=("dq", "geometric"), seed=21, scheduler="local:2",
                      plots=False)
    assert dask["engine"] == "Dask local:2" and pool["engine"].startswith("2 worker")
    assert [r["run"] for r in dask["runs_detail"]] == [0, 1, 2, 3]
    _same_study(pool, dask)


def test_dask_tasks_of_several_runs_match_the_process_pool(sim1, monkeypatch) -> None:
    """Runs sent to the cluster several to a task come back as the pool's, in run order."""
    pytest.importorskip("distributed")
    monkeypatch.setattr(engines, "TASKS_PER_WORKER", 1)  # 6 runs on 2 workers: tasks of 3, 2, 1
    assert task_chunks(range(6), 2) == [[0, 1, 2], [3, 4], [5]]
    pool = montecarlo(sim1, runs=6, controllers=("dq",), seed=4, workers=2, plots=False)
    dask = montecarlo(sim1, runs=6, controllers=("dq",), seed=4, scheduler="local:2", plots=False)
    assert [r["run"] for r in dask["runs_detail"]] == list(range(6))
    _same_study(pool, dask)


def test_task_chunks_cover_every_run_once_in_order() -> None:
    for n, workers in ((1, 2), (7, 2), (100, 2), (1000, 2), (1000, 64), (333, 3), (50, 0)):
        chunks = task_chunks(list(range(5, 5 + n)), workers)
        assert [i for c in chunks for i in c] == list(range(5, 5 + n))
        assert all(1 <= len(c) <= engines.MAX_RUNS_PER_TASK for c in chunks)
        assert [len(c) for c in chunks] == sorted((len(c) for c in chunks), reverse=True)  # big first
        assert len(chunks[-1]) == 1
    # a few runs per worker: one run a task; many: full tasks, far fewer than runs
    assert all(len(c) == 1 for c in task_chunks(range(8), 2))
    assert len(task_chunks(range(1000), 2)) < 1000 / 4


def test_run_series_round_trip_exactly_and_old_lists_still_read() -> None:
    import numpy as np

    rng = np.random.default_rng(3)
    series = {"dt": 0.01, "err_norm": rng.normal(size=1500) * 1e-3, "load_speed": rng.random(1500),
              "ref_speed": np.array([0.0, -0.0, 5e-324, 1.7976931348623157e308, np.nan])}
    result = {"run": 4, "dq": {"err_max_m": 0.05, "_series": series}}
    back = decode(encode(result))
    for k in ("err_norm", "load_speed", "ref_speed"):
        assert back["dq"]["_series"][k].tobytes() == np.asarray(series[k], dtype=float).tobytes(), k
    assert back["dq"]["err_max_m"] == 0.05 and back["dq"]["_series"]["dt"] == 0.01
    assert isinstance(result["dq"]["_series"]["err_norm"], np.ndarray)  # the result itself untouched
    old = json.dumps({"run": 4, "dq": {"_series": {"dt": 0.01, "err_norm": [1.5, 2.0], "load_speed": [0.0],
                                                   "ref_speed": []}}})
    assert decode(old)["dq"]["_series"]["err_norm"].tolist() == [1.5, 2.0]


@pytest.mark.parametrize("tasks_per_worker", [4, 1])  # 6 runs: single-run tasks; tasks of 3, 2, 1
def test_dask_lost_worker_runs_are_redone_with_the_same_results(sim1, monkeypatch, tasks_per_worker) -> None:
    """A worker process dies mid-study: its runs are rescheduled on the others (the nanny
    restarts it), and the study is still the pool's, run for run — also when the lost task
    held several runs."""
    pytest.importorskip("distributed")
    monkeypatch.setattr(engines, "TASKS_PER_WORKER", tasks_per_worker)
    pool = montecarlo(sim1, runs=6, controllers=("dq",), seed=8, workers=1, plots=False)
    with DaskEngine("local:2") as eng:
        pids = eng._client.run(os.getpid)  # {worker address: pid} of the cluster this test started
        killed: list[int] = []

        def progress(done: int, total: int) -> None:
            if done == 1 and not killed:
                killed.append(pids[sorted(pids)[0]])
                os.kill(killed[0], signal.SIGKILL)

        dask = montecarlo(sim1, runs=6, controllers=("dq",), seed=8, engine=eng, plots=False,
                          progress=progress)
    assert killed
    _same_study(pool, dask)


def test_scheduler_addresses() -> None:
    assert check_scheduler("tcp://10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert check_scheduler("local:3") == "local:3"
    for bad in ("local:0", "10.0.0.5:8786", "tcp://host", "http://h:1"):
        with pytest.raises(MonteCarloError, match="--scheduler"):
            check_scheduler(bad)


def test_unreachable_scheduler_is_one_error() -> None:
    pytest.importorskip("distributed")
    eng = DaskEngine("tcp://127.0.0.1:9", connect_timeout_s=2.0)
    with pytest.raises(MonteCarloError, match="cannot reach the Dask scheduler"), eng:
        pass


# ---------------------------------------------------------------------------------------------
# resume


def _interrupt_at(n: int):
    def progress(done: int, total: int) -> None:
        if done == n:
            raise KeyboardInterrupt

    return progress


def test_interrupted_study_resumes_without_redoing_runs(sim1, tmp_path: Path) -> None:
    fresh = montecarlo(sim1, runs=5, controllers=("dq",), seed=3, workers=1, plots=False)
    with pytest.raises(KeyboardInterrupt):
        montecarlo(sim1, runs=5, controllers=("dq",), seed=3, workers=1, out_dir=tmp_path, plots=False,
                   progress=_interrupt_at(2))
    lines = (tmp_path / RUNS_JSONL).read_text().splitlines()
    assert len(lines) == 1 + 2 and "study" in json.loads(lines[0])
    # a crash mid-write leaves a torn last line: it is dropped and the run redone
    with (tmp_path / RUNS_JSONL).open("a") as fh:
        fh.write('{"run": 2, "dq": {"compl')
    ticks: list[tuple[int, int]] = []
    res = montecarlo(sim1, runs=5, controllers=("dq",), seed=3, workers=1, out_dir=tmp_path, plots=False,
                     resume=True, progress=lambda d, t: ticks.append((d, t)))
    assert ticks == [(2, 5), (3, 5), (4, 5), (5, 5)]  # only runs 2..4 flew
    assert res["runs_restored"] == 2 and res["interrupted"] is False
    _same_study(fresh, res)
    assert json.loads((tmp_path / MONTECARLO_JSON).read_text())["runs_finished"] == 5
    assert len((tmp_path / RUNS_JSONL).read_text().splitlines()) == 1 + 5


def test_resume_may_ask_for_more_runs(sim1, tmp_path: Path) -> None:
    montecarlo(sim1, runs=2, controllers=("dq",), seed=6, workers=1, out_dir=tmp_path, plots=False)
    more = montecarlo(sim1, runs=4, controllers=("dq",), seed=6, workers=2, out_dir=tmp_path, plots=False,
                      resume=True)
    fresh = montecarlo(sim1, runs=4, controllers=("dq",), seed=6, workers=1, plots=False)
    assert more["runs_restored"] == 2
    _same_study(fresh, more)


def test_resume_refuses_another_study(sim1, tmp_path: Path) -> None:
    montecarlo(sim1, runs=1, controllers=("dq",), seed=6, workers=1, out_dir=tmp_path, plots=False)
    with pytest.raises(MonteCarloError) as exc:
        montecarlo(sim1, runs=1, controllers=("dq",), seed=7, workers=1, out_dir=tmp_path, plots=False,
                   resume=True)
    msg = str(exc.value)
    assert "\n" not in msg and RUNS_JSONL in msg and "seed" in msg and "was 6, now 7" in msg
    with pytest.raises(MonteCarloError, match="--resume needs an output directory"):
        montecarlo(sim1, runs=1, controllers=("dq",), seed=7, workers=1, plots=False, resume=True)


# ---------------------------------------------------------------------------------------------
# sweeps


def test_parse_sweep() -> None:
    ax = parse_sweep("controller.dq.k_pl.real[2]=20, 30.5")
    assert ax.path == ("controller", "dq", "k_pl", "real", 2) and ax.values == (20, 30.5)
    for bad, what in (("controller.dq.k_pl", "KEY=V1"), ("a..b=1", "dotted"), ("x=", "no values"),
                      ("x=1,1", "twice")):
        with pytest.raises(MonteCarloError, match=what):
            parse_sweep(bad)


def test_bad_sweep_key_names_the_key(sim1) -> None:
    for text, field in (("controller.dq.k_xx=1,2", "k_xx"), ("phases.raise.duration_s=-1", "duration_s"),
                        ("nonsense=1", "nonsense")):
        ax = parse_sweep(text)
        with pytest.raises(MonteCarloError) as exc:
            mission_variant(sim1, [(ax, ax.values[0])])
        msg = str(exc.value)
        assert msg.startswith(f"--sweep {ax.key}: ") and field in msg and "\n" not in msg


def test_sweep_variant_sets_one_gain_and_keeps_the_rest(sim1) -> None:
    ax = parse_sweep("controller.dq.k_pl.real[2]=20")
    v = mission_variant(sim1, [(ax, 20)])
    assert v.controller.dq_gains["k_pl"]["real"][2] == 20
    assert v.controller.dq_gains["k_pl"]["real"][:2] == sim1.controller.dq_gains["k_pl"]["real"][:2]
    assert v.controller.dq_gains["k_vv"] == sim1.controller.dq_gains["k_vv"]
    vec = mission_variant(sim1, [(parse_sweep("phases.raise.duration_s=4"), 4)])
    assert vec.phases != sim1.phases and vec.sim.seed == sim1.sim.seed


def test_sweep_grid_on_the_same_draws(sim1, tmp_path: Path) -> None:
    from companion.control.gains import default_gains

    k_default = default_gains("dq").k_pl.real[2]  # the default gain point (the rule's, not a literal)
    axes = [parse_sweep(f"controller.dq.k_pl.real[2]={k_default!r},20")]
    with PoolEngine(1) as eng:
        sw = sweep_study(sim1, axes, tmp_path, engine=eng, runs=2, controllers=("dq",), seed=4, plots=False)
    labels = [p["label"] for p in sw["points"]]
    assert labels[0].startswith("controller.dq.k_pl.real[2]=")
    assert labels[1] == "controller.dq.k_pl.real[2]=20"
    a, b = sw["results"]
    # the same plant draws at every point, and the default gain point is the plain study
    assert [r["plant"] for r in a["runs_detail"]] == [r["plant"] for r in b["runs_detail"]]
    plain = montecarlo(sim1, runs=2, controllers=("dq",), seed=4, workers=1, plots=False)
    _same_study(plain, a)
    assert _per_run(a) != _per_run(b)
    cmp = [c for c in sw["paired_across_points"] if c["metric"] == "l2_err_m_s05"]
    assert len(cmp) == 1 and cmp[0]["n_pairs"] == 2 and cmp[0]["diff"] == "p0 - p1"
    on_disk = json.loads((tmp_path / SWEEP_JSON).read_text())
    assert len(on_disk["points"]) == 2
    assert (tmp_path / "point-00" / MONTECARLO_JSON).exists()
    assert (tmp_path / "point-01" / RUNS_JSONL).exists()


# ---------------------------------------------------------------------------------------------
# the command: progress bar, sweep, missing extras


def _main(args: list[str]) -> int:
    from companion.cli import main

    return main(["montecarlo", str(MISSION), *args])


def test_cli_progress_bar_runs(tmp_path: Path, capsys) -> None:
    rc = _main(["--runs", "2", "--controllers", "dq", "--workers", "1", "--out", str(tmp_path), "--no-plots"])
    err = capsys.readouterr().err
    assert rc in (0, 1)
    assert "2/2" in err and "montecarlo" in err and "Traceback" not in err


def test_cli_sweep(tmp_path: Path, capsys) -> None:
    rc = _main(["--runs", "1", "--controllers", "dq", "--workers", "1", "--out", str(tmp_path), "--no-plots",
                "--no-progress", "--sweep", "controller.dq.k_pl.real[2]=30.25,20"])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    assert "sweep point p0 (controller.dq.k_pl.real[2]=30.25)" in out and "sweep point p1" in out
    assert "across points, dq l2_err_m_s05 (p0 - p1" in out
    assert (tmp_path / SWEEP_JSON).exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["--sweep", "controller.dq.bogus=1"], "--sweep controller.dq.bogus: "),
    (["--sweep", "novalue"], "--sweep: expected KEY=V1"),
    (["--scheduler", "localhost"], "--scheduler: expected tcp://HOST:PORT"),
])
def test_cli_bad_cluster_or_sweep_flags(tmp_path: Path, capsys, args: list[str], needle: str) -> None:
    rc = _main(["--runs", "1", "--out", str(tmp_path), "--no-progress", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and needle in err


def test_cli_scheduler_without_the_cluster_extra(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if `cargo-dq[cluster]` were not installed
    rc = _main(["--runs", "1", "--out", str(tmp_path), "--no-progress", "--scheduler", "local:2"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == "companion montecarlo: --scheduler: Dask distributed is not installed: " \
                  "pip install 'cargo-dq[cluster]'\n"


def test_figures_skipped_without_matplotlib(sim1, tmp_path: Path, monkeypatch) -> None:
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = montecarlo(sim1, runs=1, controllers=("dq",), seed=0, workers=1, out_dir=tmp_path)
    assert res["figures"] == [] and res["plots_skipped"] == PLOTS_EXTRA
    assert (tmp_path / MONTECARLO_JSON).exists()


def test_the_same_mission_file_named_another_way_is_the_same_study(sim1, tmp_path: Path, monkeypatch) -> None:
    from companion.mission.load import load_mission
    from companion.offline.montecarlo.store import fingerprint
    from companion.offline.montecarlo.study import study_spec

    monkeypatch.chdir(MISSION.parent)
    other = load_mission(MISSION.name)  # a relative path, from another working directory
    assert other.source != sim1.source

    def spec(m):
        return study_spec(m, 3, ("dq",), 1, None, "torque", None, None)

    assert fingerprint(spec(other)) == fingerprint(spec(sim1))
    seed_2 = study_spec(other, 3, ("dq",), 2, None, "torque", None, None)
    assert fingerprint(spec(other)) != fingerprint(seed_2)
