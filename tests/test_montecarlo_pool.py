"""The process pool survives a worker process that dies: the unfinished runs go to a fresh pool
(bounded retries), and when workers keep dying the study stops with one clear error instead of
waiting forever (what `multiprocessing.Pool` does)."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from companion.offline.montecarlo import MonteCarloError, engines
from companion.offline.montecarlo.engines import PoolEngine
from companion.offline.montecarlo.runner import RunSpec

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(),
                                reason="the fake run is inherited by forked workers")

SPEC = RunSpec(mission=None, controllers=("dq",), seed=0, runs=6, snr_db=40.0, attitude_path="torque")


def _fake_runs(monkeypatch: pytest.MonkeyPatch, kill_marker: Path | None, always_kill: bool,
               how: str = "sigkill") -> None:
    """Runs that return their index; run 3 ends its worker (once, or every time): SIGKILL, or
    `os._exit` (a worker that exits without a word, as native code calling exit() does)."""

    def run_one(spec: RunSpec, i: int) -> dict[str, Any]:
        if i == 3 and (always_kill or (kill_marker is not None and not kill_marker.exists())):
            if kill_marker is not None:
                kill_marker.write_text("killed")
            if how == "exit":
                os._exit(3)
            os.kill(os.getpid(), signal.SIGKILL)
        return {"run": i, "pid": os.getpid()}

    monkeypatch.setattr(engines, "run_one", run_one)
    monkeypatch.setattr(engines, "warm_up", lambda spec: None)


def test_a_worker_killed_once_is_retried_and_every_run_finishes(monkeypatch, tmp_path) -> None:
    marker = tmp_path / "killed"
    _fake_runs(monkeypatch, marker, always_kill=False)
    results = list(PoolEngine(2, retries=2).map(SPEC, range(6)))
    assert marker.exists()  # a worker really died
    assert sorted(r["run"] for r in results) == list(range(6))  # each run once, none lost or doubled


def test_a_worker_that_os_exits_once_is_retried_and_every_run_finishes(monkeypatch, tmp_path) -> None:
    marker = tmp_path / "exited"
    _fake_runs(monkeypatch, marker, always_kill=False, how="exit")
    results = list(PoolEngine(2, retries=1).map(SPEC, range(6)))
    assert marker.exists()
    assert sorted(r["run"] for r in results) == list(range(6))


@pytest.mark.parametrize("how", ["sigkill", "exit"])
def test_workers_that_keep_dying_end_the_study_with_one_clear_error(monkeypatch, how: str) -> None:
    _fake_runs(monkeypatch, None, always_kill=True, how=how)
    got: list[int] = []
    with pytest.raises(MonteCarloError) as ei:
        for r in PoolEngine(2, retries=1).map(SPEC, range(6)):
            got.append(r["run"])
    msg = str(ei.value)
    assert "died 2 times" in msg and "3" in msg and "--resume" in msg
    assert 3 not in got


def test_retries_must_not_be_negative() -> None:
    with pytest.raises(ValueError):
        PoolEngine(2, retries=-1)
