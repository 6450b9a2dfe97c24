"""The study: one mission × Monte Carlo draws × controllers, on an engine, streamed to the resume
store, aggregated and written to `DIR/montecarlo.json` (+ figures). No printing: progress goes to
the `progress(done, total)` callback, called once at the start (with the runs restored from disk)
and after each finished run."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from companion.offline.montecarlo.engines import DaskEngine, PoolEngine
from companion.offline.montecarlo.runner import RunSpec
from companion.offline.montecarlo.statistics import aggregate
from companion.offline.montecarlo.store import RunStore

log = logging.getLogger(__name__)

MONTECARLO_JSON = "montecarlo.json"
# The Monte Carlo setup (chosen for the ≤ 10 s target, measured in docs/results.md): the paper's
# torque-level attitude law (Sim 2 is torque-level; ~20 % cheaper than the inner loop), the
# mission's physics step, each run stopped when Track ends (Hold adds nothing to the metrics)
# or at its first abort, and only Track rows kept.
MC_ATTITUDE_PATH = "torque"
MC_STOP_AFTER = "Track"
PLOTS_EXTRA = "matplotlib is not installed (pip install 'cargo-dq[plots]')"

Progress = Callable[[int, int], None]


def make_engine(workers: int = 1, scheduler: str | None = None) -> PoolEngine | DaskEngine:
    return DaskEngine(scheduler) if scheduler is not None else PoolEngine(workers)


def study_spec(mission: Any, runs: int, controllers: Sequence[str], seed: int | None, snr_db: float | None,
               attitude_path: str, physics_dt_s: float | None, sim_kwargs: dict[str, Any] | None) -> RunSpec:
    """The RunSpec of a study, defaults filled in from the mission; bad values raise ValueError."""
    if runs < 1:
        raise ValueError("runs must be >= 1")
    kw = dict(sim_kwargs or {})
    if snr_db is None:
        snr_db = float(mission.montecarlo.snr_db)
    if seed is None:  # the mission's sim.seed (0 when it has none)
        seed = int(getattr(mission.sim, "seed", 0))
    if physics_dt_s is None:  # default: the mission's physics step
        physics_dt_s = float(mission.sim.dt_s)
    control_dt = 1.0 / float(mission.sim.control_rate_hz)
    if not (physics_dt_s > 0.0 and abs(round(control_dt / physics_dt_s) * physics_dt_s - control_dt) < 1e-9):
        raise ValueError(f"physics step {physics_dt_s:g} s must be positive and divide the control period "
                         f"{control_dt:g} s")
    kw.setdefault("physics_dt_s", physics_dt_s)
    kw.setdefault("stop_after_mode", MC_STOP_AFTER)
    kw.setdefault("stop_on_abort", True)
    if "row_fn" not in kw:
        kw.setdefault("keep_mode", "Track")  # the rows the metrics read, as columns
    return RunSpec(mission, tuple(controllers), seed, runs, float(snr_db), attitude_path, kw)


def montecarlo(
    mission: Any,
    runs: int = 100,
    controllers: Sequence[str] = ("dq", "geometric"),
    seed: int | None = None,
    workers: int = 1,
    out_dir: Path | str | None = None,
    *,
    snr_db: float | None = None,
    attitude_path: str = MC_ATTITUDE_PATH,
    physics_dt_s: float | None = None,
    plots: bool = True,
    progress: Progress | None = None,
    sim_kwargs: dict[str, Any] | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    engine: PoolEngine | DaskEngine | None = None,
) -> dict[str, Any]:
    """Run the study; returns the `montecarlo.json` content (also written to `out_dir`, with every
    run streamed to `out_dir/runs.jsonl` as it finishes). `seed` None takes the mission's
    `sim.seed`. The runs execute on `engine` (an entered PoolEngine/DaskEngine, kept open across
    sweep points) or, without one, on `scheduler` (Dask) or a pool of `workers` processes.
    `resume` reuses the finished runs of `out_dir/runs.jsonl` (the same study) and runs the rest."""
    spec = study_spec(mission, runs, controllers, seed, snr_db, attitude_path, physics_dt_s, sim_kwargs)
    if engine is None:
        with make_engine(workers, scheduler) as eng:
            return _study(spec, eng, out_dir, plots, progress, resume)
    return _study(spec, engine, out_dir, plots, progress, resume)


def _study(spec: RunSpec, engine: PoolEngine | DaskEngine, out_dir: Path | str | None, plots: bool,
           progress: Progress | None, resume: bool) -> dict[str, Any]:
    od = Path(out_dir) if out_dir is not None else None
    store = RunStore(od, spec, resume=resume)
    wall0 = time.perf_counter()
    interrupted = False
    todo = store.todo(spec.runs)
    try:
        if progress:
            progress(len(store.done), spec.runs)
        for r in engine.map(spec, todo):
            store.add(r)
            if progress:
                progress(len(store.done), spec.runs)
    except KeyboardInterrupt:
        # keep what finished: the partial study is written below, then the interrupt goes on
        if not store.done:
            store.close()
            raise
        interrupted = True
        log.warning("Monte Carlo interrupted after %d of %d runs; writing the partial study",
                    len(store.done), spec.runs)
    finally:
        store.close()
    out = summarise(spec, store.ordered(), engine.description, time.perf_counter() - wall0, interrupted,
                    store.restored)
    if od is not None:
        write_json(od / MONTECARLO_JSON, out)
        if plots:
            out["figures"], out["plots_skipped"] = draw_figures(out, od)
    if interrupted:
        raise KeyboardInterrupt
    return out


def summarise(spec: RunSpec, results: list[dict[str, Any]], engine: str, wall_s: float, interrupted: bool,
              restored: int) -> dict[str, Any]:
    from companion.logs.summary import clean_json

    dm = spec.mission.montecarlo.disturbance
    agg = aggregate(results, spec.controllers, spec.seed)
    public_runs = [{k: ({kk: vv for kk, vv in v.items() if kk != "_series"} if isinstance(v, dict) else v)
                    for k, v in r.items()} for r in results]
    out: dict[str, Any] = {
        "mission": getattr(spec.mission, "name", None),
        "runs": spec.runs,
        "controllers": list(spec.controllers),
        "seed": spec.seed,
        "engine": engine,
        "snr_db": spec.snr_db,
        "attitude_path": spec.attitude_path,
        "sim_kwargs": {k: (v if isinstance(v, int | float | str | bool) else getattr(v, "__name__", str(v)))
                       for k, v in spec.sim_kwargs.items()},
        "disturbance": {"model": dm.model, "force_sigma_n": dm.force_sigma_n,
                        "torque_sigma_nm": dm.torque_sigma_nm, "tau_s": dm.tau_s,
                        "on": "UAV force (ENU) and torque (FLU), same draws for every controller"},
        "perturbed": list(spec.mission.montecarlo.perturb),
        "parameter_model": "plant x + N(0, (|x|·10^(−snr_db/20))²) for each perturbed parameter "
                           "(J_v per diagonal entry); controllers keep the nominal values",
        "wall_time_s": wall_s,
        "interrupted": interrupted,
        "runs_finished": len(results),
        "runs_restored": restored,
        **agg,
        "runs_detail": public_runs,
    }
    out = clean_json(out)
    out["figures"] = []
    out["plots_skipped"] = None
    return out


def write_json(path: Path, obj: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)


def draw_figures(out: dict[str, Any], od: Path) -> tuple[list[str], str | None]:
    """The study's figures, or ([], why) when they cannot be drawn (matplotlib absent: one line)."""
    try:
        from companion.logs.plots import plot_montecarlo
    except ImportError as exc:
        if getattr(exc, "name", "") and str(exc.name).split(".")[0] == "matplotlib":
            return [], PLOTS_EXTRA
        return [], f"plots unavailable: {exc}"
    try:
        return [str(p) for p in plot_montecarlo({**out, "runs": out["runs_detail"]}, od)], None
    except ImportError as exc:  # matplotlib imported lazily inside the plot module
        if str(getattr(exc, "name", "") or "").split(".")[0] == "matplotlib":
            return [], PLOTS_EXTRA
        return [], f"plots failed: {exc}"
    except Exception as exc:
        log.warning("Monte Carlo plots failed: %s", exc)
        return [], f"plots failed: {type(exc).__name__}: {exc}"
