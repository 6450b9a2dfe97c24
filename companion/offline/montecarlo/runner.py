"""One Monte Carlo run, as a worker executes it: every controller flies the mission on the same
perturbed plant and disturbance draws of run i. `RunSpec` is everything a worker needs, frozen
and picklable, so the process pool and Dask run the very same function on the very same input."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from companion.offline.montecarlo.draws import make_disturbance, perturb_params, run_generator
from companion.offline.montecarlo.metrics import run_metrics


@dataclass(frozen=True)
class RunSpec:
    mission: Any
    controllers: tuple[str, ...]
    seed: int
    runs: int
    snr_db: float
    attitude_path: str
    sim_kwargs: dict[str, Any] = field(default_factory=dict)


def nominal_plant(mission: Any) -> Any:
    return mission.vehicle


def run_one(spec: RunSpec, i: int) -> dict[str, Any]:
    """Run index i for every controller, on the same perturbed plant and disturbance draws."""
    from companion.offline.simulate import simulate

    mission = spec.mission
    nominal = nominal_plant(mission)
    mc = mission.montecarlo
    dm = mc.disturbance
    control_dt = 1.0 / float(mission.sim.control_rate_hz)
    out: dict[str, Any] = {"run": i}
    for ctrl in spec.controllers:
        rng = run_generator(spec.seed, i, spec.runs)  # same draws for every controller
        plant = perturb_params(nominal, rng, spec.snr_db, mc.perturb)
        dist = make_disturbance(dm.model, dm.force_sigma_n, dm.torque_sigma_nm, dm.tau_s, control_dt, rng)
        sim_seed = int(rng.integers(0, 2**31))
        if "plant" not in out:
            out["plant"] = {
                "m_v_kg": plant.m_v_kg, "m_l_kg": plant.m_l_kg, "cable_length_m": plant.cable_length_m,
                "inertia_diag_kg_m2": list(plant.inertia_diag_kg_m2),
            }
        t0 = time.perf_counter()
        try:
            res = simulate(mission, ctrl, seed=sim_seed, attitude_path=spec.attitude_path,
                           plant_params=plant, disturbance=dist, out_dir=None, **spec.sim_kwargs)
            m = run_metrics(res.custom_rows if "row_fn" in spec.sim_kwargs else res.columns, res.summary)
            m["sim_time_s"] = res.summary.get("sim_time_s")  # simulated time flown (for throughput)
        except Exception as exc:  # one bad run must not kill the study; it is reported as failed
            m = run_metrics([], {"completed": False, "reason": f"error: {type(exc).__name__}: {exc}"})
        m["wall_s"] = time.perf_counter() - t0
        out[ctrl] = m
    return out


def warm_up(spec: RunSpec) -> None:
    """Compile (or load from numba's cache) the plant's kernels and import the closed loop: a
    0.02 s flight, once per worker process; and the derived columns' kernel the metrics use (the
    short flight keeps no Track row, so it would load in every forked worker's first run)."""
    from companion.logs.columns import warm_up as columns_warm_up
    from companion.offline.simulate import simulate

    simulate(spec.mission, spec.controllers[0], seed=0, attitude_path=spec.attitude_path,
             physics_dt_s=spec.sim_kwargs.get("physics_dt_s"), max_time_s=0.02)
    columns_warm_up()
