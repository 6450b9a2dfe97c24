"""Monte Carlo robustness study (the paper's Sim 2): perturbed plants, disturbed inputs, every
controller flown on the same draws, compared run by run; on a local process pool or a Dask
cluster, streamed to disk and resumable, optionally over a sweep grid.

- draws: the run's Generator, the perturbed plant, the input disturbance;
- metrics: per-run metrics over the Track phase;
- runner: one run (every controller) as a worker executes it;
- engines: the process pool and Dask;
- store: the resume store (runs.jsonl);
- statistics: summaries, mean series, paired comparisons (controllers; sweep points);
- study: `montecarlo(...)`, the study;
- sweep: grids of mission variants × the same draws.

Run i draws everything from `SeedSequence(seed, spawn_key=(i,))`, so the per-run results depend
only on the seed: not on the engine, the worker count, the order runs finish in, or a resume.
"""

from companion.offline.montecarlo.draws import (
    DEFAULT_SNR_DB,
    PERTURBABLE,
    HeldDisturbance,
    OUDisturbance,
    make_disturbance,
    perturb_params,
    run_generator,
    snr_sigma,
)
from companion.offline.montecarlo.engines import DaskEngine, PoolEngine, check_scheduler
from companion.offline.montecarlo.metrics import METRICS, mc_row, run_metrics
from companion.offline.montecarlo.runner import RunSpec, nominal_plant, run_one
from companion.offline.montecarlo.statistics import (
    BOOTSTRAP_RESAMPLES,
    aggregate,
    bootstrap_ci,
    compare_points,
    paired,
)
from companion.offline.montecarlo.store import RUNS_JSONL, MonteCarloError, RunStore
from companion.offline.montecarlo.study import (
    MC_ATTITUDE_PATH,
    MC_STOP_AFTER,
    MONTECARLO_JSON,
    make_engine,
    montecarlo,
)
from companion.offline.montecarlo.sweep import SWEEP_JSON, SweepAxis, parse_sweep, sweep_study

_nominal_plant = nominal_plant  # the name older callers use

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "DEFAULT_SNR_DB",
    "MC_ATTITUDE_PATH",
    "MC_STOP_AFTER",
    "METRICS",
    "MONTECARLO_JSON",
    "PERTURBABLE",
    "RUNS_JSONL",
    "SWEEP_JSON",
    "DaskEngine",
    "HeldDisturbance",
    "MonteCarloError",
    "OUDisturbance",
    "PoolEngine",
    "RunSpec",
    "RunStore",
    "SweepAxis",
    "aggregate",
    "bootstrap_ci",
    "check_scheduler",
    "compare_points",
    "make_disturbance",
    "make_engine",
    "mc_row",
    "montecarlo",
    "nominal_plant",
    "paired",
    "parse_sweep",
    "perturb_params",
    "run_generator",
    "run_metrics",
    "run_one",
    "snr_sigma",
    "sweep_study",
]
