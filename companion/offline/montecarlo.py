"""Monte Carlo robustness study (the paper's Sim 2): perturbed plants, disturbed inputs, two
controllers flown on the same draws, compared run by run.

Model of one run i (all draws from `SeedSequence(seed).spawn(runs)[i]`, so run i is the same
whatever the number of workers and whichever controller flies it):

- **parameter uncertainty**: the PLANT's parameters named in the mission's
  `montecarlo.perturb` (default m_v, m_l, l and each diagonal entry of J_v) get white Gaussian
  noise at SNR `snr_db` (mission `montecarlo.snr_db`, default 35 dB): x' = x + N(0, σ²),
  σ = |x|·10^(−snr_db/20) (≈ 1.8 % at 35 dB). The controllers keep the nominal values.
- **input disturbances** (mission `montecarlo.disturbance`): a force on the UAV (ENU, N) and a
  torque on it (FLU, N·m), per axis with standard deviations force_sigma_n / torque_sigma_nm,
  `model` none | constant (one draw per run) | white (a new draw every control period, held) |
  ou (Ornstein-Uhlenbeck with time constant tau_s; the default), drawn from the run's own
  Generator so every controller meets the same disturbance signal.
- every controller in `controllers` flies the mission (Setup → Pull → Raise → Track, stopped when
  Track ends) on that plant with those disturbances; metrics are taken over the Track phase, on
  time since Track began. A run that aborts stops there (failed, with the abort's reason).
  Default setup (`attitude_path` / `physics_dt_s` change it): the paper's torque-level attitude
  law and the mission's physics step.

Per run and controller: completed, L2 norm of the load position error over Track
(sqrt(∫|e|² dt), m·s^0.5), max and RMS error, velocity smoothness (RMS jerk of the load and of
the UAV velocity: second differences of the velocity at the control rate, m/s³). Across runs:
mean/std of |e(t)| and of the load speed over time, per-controller statistics, and for each pair
a paired comparison (runs where each is better, mean difference with a seeded percentile
bootstrap 95 % CI). Runs go to a `multiprocessing` pool of `workers` processes; results are
ordered by run index, so the output depends only on `seed` (and not on the worker count).
No printing: progress goes to the `progress` callback.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

MONTECARLO_JSON = "montecarlo.json"
# The Monte Carlo setup (chosen for the ≤ 10 s target, measured in docs/results.md): the paper's
# torque-level attitude law (Sim 2 is torque-level; ~20 % cheaper than the inner loop), the
# mission's physics step, each run stopped when Track ends (Hold adds nothing to the metrics)
# or at its first abort, and only Track rows kept.
MC_ATTITUDE_PATH = "torque"
MC_STOP_AFTER = "Track"
DEFAULT_SNR_DB = 35.0
BOOTSTRAP_RESAMPLES = 10_000


def snr_sigma(x: float, snr_db: float) -> float:
    """σ of white noise at `snr_db` on a value x: |x|·10^(−snr_db/20)."""
    return abs(x) * 10.0 ** (-snr_db / 20.0)


def run_generator(seed: int, run_index: int, runs: int) -> np.random.Generator:
    """The Generator of run `run_index` (of `runs`), independent of the worker layout: the
    child `SeedSequence(seed).spawn(runs)[run_index]`, built directly (spawn_key = (index,))."""
    if not 0 <= run_index < runs:
        raise ValueError(f"run index {run_index} outside 0..{runs - 1}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run_index,))))


PERTURBABLE = ("m_v", "m_l", "cable_length", "inertia")


def perturb_params(params: Any, rng: np.random.Generator, snr_db: float = DEFAULT_SNR_DB,
                   perturb: Sequence[str] = PERTURBABLE) -> Any:
    """`params` (a VehicleParams) with m_v, m_l, cable length and the J_v diagonal perturbed
    (only those named in `perturb`; six normals are drawn either way, so the draws of the other
    parameters do not depend on the selection)."""
    z = rng.standard_normal(6)
    j = params.inertia_diag_kg_m2
    on = set(perturb)

    def pert(x: float, k: int, name: str) -> float:
        return x + snr_sigma(x, snr_db) * float(z[k]) if name in on else x

    return replace(
        params,
        m_v_kg=pert(params.m_v_kg, 0, "m_v"),
        m_l_kg=pert(params.m_l_kg, 1, "m_l"),
        cable_length_m=pert(params.cable_length_m, 2, "cable_length"),
        inertia_diag_kg_m2=tuple(pert(j[k], 3 + k, "inertia") for k in range(3)),
    )


def _ou_run_py(x: np.ndarray, a: float, c: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
    """out[k, :6] = x_k; x_{k+1} = a x_k + c z_k, in place on x (the OU recursion, one IEEE
    multiply-add per element, so the JIT and plain versions agree bit for bit)."""
    for k in range(z.shape[0]):
        for i in range(6):
            out[k, i] = x[i]
            x[i] = a * x[i] + c[i] * z[k, i]


try:  # numba is a dependency (sitl_sim's kernels); plain Python is the fallback
    from numba import njit as _njit

    _ou_run = _njit(cache=True)(_ou_run_py)
except ImportError:  # pragma: no cover
    _ou_run = _ou_run_py


class HeldWhiteDisturbance:
    """Zero-mean Gaussian force (ENU) and torque (FLU) on the UAV, a new draw every `hold_s`
    (the control period), held in between; its own Generator, so it is the same sequence for
    every controller. `sample_block` gives exactly the values of the same `sample` calls."""

    def __init__(self, force_sigma_n: float, torque_sigma_nm: float, hold_s: float,
                 rng: np.random.Generator) -> None:
        self.scale = np.array([force_sigma_n] * 3 + [torque_sigma_nm] * 3 + [0.0] * 3)
        self.hold_s, self.rng = hold_s, rng
        self._next_t = -math.inf
        self._row = np.zeros(9)

    def _at(self, t_s: float) -> np.ndarray:
        if t_s >= self._next_t - 1e-12:
            self._row = np.concatenate([self.rng.standard_normal(6), np.zeros(3)]) * self.scale
            self._next_t = (t_s if self._next_t == -math.inf else self._next_t) + self.hold_s
        return self._row

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.stack([self._at(t0_s + k * dt_s) for k in range(n)])

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> Any:
        from sitl_sim.plant.disturbance import DisturbanceSample

        r = self._at(t_s).tolist()
        return DisturbanceSample(force_enu_n=(r[0], r[1], r[2]), torque_flu_nm=(r[3], r[4], r[5]))


class OUDisturbance:
    """Ornstein-Uhlenbeck (first-order Gauss-Markov) force and torque on the UAV: per axis
    x' = −x/τ + noise, stationary standard deviation σ, started from its stationary law and
    propagated exactly per physics step (x ← a x + σ√(1−a²) n, a = e^(−dt/τ)). Each `sample`
    call returns the current value, then advances one step; `sample_block` gives exactly the
    values of the same calls."""

    def __init__(self, force_sigma_n: float, torque_sigma_nm: float, tau_s: float,
                 rng: np.random.Generator) -> None:
        self.sig = np.array([force_sigma_n] * 3 + [torque_sigma_nm] * 3, dtype=float)
        self.tau_s = tau_s
        self.rng = rng
        self.x = self.sig * rng.standard_normal(6)
        self._dt: float | None = None
        self._a = 0.0
        self._c = np.zeros(6)

    def _coef(self, dt_s: float) -> None:
        if dt_s != self._dt:
            a = math.exp(-dt_s / self.tau_s)
            self._dt = dt_s
            self._a = a
            self._c = self.sig * math.sqrt(1.0 - a * a)

    def sample_block(self, t0_s: float, dt_s: float, n: int, rng: np.random.Generator) -> np.ndarray:
        self._coef(dt_s)
        z = self.rng.standard_normal((n, 6))
        out = np.zeros((n, 9))
        _ou_run(self.x, self._a, self._c, z, out)
        return out

    def sample(self, t_s: float, dt_s: float, rng: np.random.Generator) -> Any:
        from sitl_sim.plant.disturbance import DisturbanceSample

        r = self.sample_block(t_s, dt_s, 1, rng)[0].tolist()
        return DisturbanceSample(force_enu_n=(r[0], r[1], r[2]), torque_flu_nm=(r[3], r[4], r[5]))


def make_disturbance(model: str, force_sigma_n: float, torque_sigma_nm: float, tau_s: float,
                     control_dt_s: float, rng: np.random.Generator) -> Any:
    """The input disturbance of one run: `model` none | constant (one draw per run, held) |
    white (a draw per control period) | ou (Ornstein-Uhlenbeck, time constant tau_s), with
    per-axis standard deviations on the UAV force (N, ENU) and torque (N·m, FLU)."""
    from sitl_sim.plant.disturbance import ConstantDisturbance

    own = np.random.Generator(np.random.PCG64(int(rng.integers(0, 2**63))))
    if model == "none":
        return None
    if model == "constant":
        z = own.standard_normal(6)
        return ConstantDisturbance(force_enu_n=tuple(float(force_sigma_n * v) for v in z[:3]),
                                   torque_flu_nm=tuple(float(torque_sigma_nm * v) for v in z[3:]))
    if model == "white":
        return HeldWhiteDisturbance(force_sigma_n, torque_sigma_nm, control_dt_s, own)
    if model == "ou":
        return OUDisturbance(force_sigma_n, torque_sigma_nm, tau_s, own)
    raise ValueError(f"unknown disturbance model {model!r}")


def _track_arrays(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    sel = [r for r in rows if str(r.get("mode", "")).lower() == "track"]
    if not sel:
        return {}

    def col(k: str) -> np.ndarray:
        return np.array([float(r.get(k, math.nan)) for r in sel])

    t = col("t_s")
    e = np.stack([col(f"pos_err_enu_m_{c}") for c in "xyz"], axis=1)
    vl = np.stack([col(f"load_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    vu = np.stack([col(f"uav_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    vr = np.stack([col(f"ref_vel_enu_m_s_{c}") for c in "xyz"], axis=1)
    return {"t": t - t[0], "e": e, "vl": vl, "vu": vu, "vr": vr}


def _rms_jerk(v: np.ndarray, dt: float) -> float | None:
    if len(v) < 3:
        return None
    j = (v[2:] - 2.0 * v[1:-1] + v[:-2]) / (dt * dt)
    return float(np.sqrt(np.mean(np.sum(j * j, axis=1))))


def mc_row(t_s: float, mode: str, state: Any, step: Any) -> dict[str, Any] | None:
    """The slim row Monte Carlo keeps: Track only, the columns its metrics read (same names and
    definitions as companion.logs.runlog.make_row)."""
    if mode != "Track":
        return None
    ref = step.reference
    lp, lv, uv = state.load_pos_enu_m, state.load_vel_enu_m_s, state.uav_vel_enu_m_s
    rp, rv = ref.pos_enu_m, ref.vel_enu_m_s
    return {
        "t_s": t_s, "mode": mode,
        "pos_err_enu_m_x": lp[0] - rp[0], "pos_err_enu_m_y": lp[1] - rp[1], "pos_err_enu_m_z": lp[2] - rp[2],
        "load_vel_enu_m_s_x": lv[0], "load_vel_enu_m_s_y": lv[1], "load_vel_enu_m_s_z": lv[2],
        "uav_vel_enu_m_s_x": uv[0], "uav_vel_enu_m_s_y": uv[1], "uav_vel_enu_m_s_z": uv[2],
        "ref_vel_enu_m_s_x": rv[0], "ref_vel_enu_m_s_y": rv[1], "ref_vel_enu_m_s_z": rv[2],
    }


def run_metrics(rows: Sequence[dict[str, Any]], summary: dict[str, Any]) -> dict[str, Any]:
    """Per-run metrics over the Track phase (see the module docstring) + the series for averaging."""
    a = _track_arrays(rows)
    out: dict[str, Any] = {
        "completed": bool(summary.get("completed")),
        "reason": summary.get("reason"),
        "lift_time_s": summary.get("lift_time_s"),
        "track_samples": 0,
        "l2_err_m_s05": None,
        "err_max_m": None,
        "err_rms_m": None,
        "load_rms_jerk_m_s3": None,
        "uav_rms_jerk_m_s3": None,
    }
    if not a or len(a["t"]) < 2:
        return out
    t = a["t"]
    dt = float(np.median(np.diff(t)))
    en = np.linalg.norm(a["e"], axis=1)
    finite = np.isfinite(en)
    out.update(
        track_samples=len(t),
        l2_err_m_s05=float(math.sqrt(np.sum(en[finite] ** 2) * dt)),
        err_max_m=float(en[finite].max()),
        err_rms_m=float(np.sqrt(np.mean(en[finite] ** 2))),
        load_rms_jerk_m_s3=_rms_jerk(a["vl"], dt),
        uav_rms_jerk_m_s3=_rms_jerk(a["vu"], dt),
    )
    out["_series"] = {
        "dt": dt,
        "err_norm": en,
        "load_speed": np.linalg.norm(a["vl"], axis=1),
        "ref_speed": np.linalg.norm(a["vr"], axis=1),
    }
    return out


# ---------------------------------------------------------------------------------------------
# one run (in a worker)

_WORKER: dict[str, Any] = {}


def _init_worker(mission: Any, controllers: Sequence[str], seed: int, runs: int, snr_db: float,
                 attitude_path: str, sim_kwargs: dict[str, Any]) -> None:
    _WORKER.update(mission=mission, controllers=tuple(controllers), seed=seed, runs=runs, snr_db=snr_db,
                   attitude_path=attitude_path, sim_kwargs=dict(sim_kwargs))


def _nominal_plant(mission: Any) -> Any:
    from companion.offline.simulate import mission_vehicle

    return mission_vehicle(mission)


def one_run(i: int) -> dict[str, Any]:
    """Run index i for every controller, on the same perturbed plant and disturbance draws."""
    from companion.offline.simulate import simulate

    w = _WORKER
    mission = w["mission"]
    nominal = _nominal_plant(mission)
    mc = mission.montecarlo
    dm = mc.disturbance
    control_dt = 1.0 / float(mission.sim.control_rate_hz)
    out: dict[str, Any] = {"run": i}
    for ctrl in w["controllers"]:
        rng = run_generator(w["seed"], i, w["runs"])  # same draws for every controller
        plant = perturb_params(nominal, rng, w["snr_db"], mc.perturb)
        dist = make_disturbance(dm.model, dm.force_sigma_n, dm.torque_sigma_nm, dm.tau_s, control_dt, rng)
        sim_seed = int(rng.integers(0, 2**31))
        if "plant" not in out:
            out["plant"] = {
                "m_v_kg": plant.m_v_kg, "m_l_kg": plant.m_l_kg, "cable_length_m": plant.cable_length_m,
                "inertia_diag_kg_m2": list(plant.inertia_diag_kg_m2),
            }
        t0 = time.perf_counter()
        try:
            res = simulate(mission, ctrl, seed=sim_seed, attitude_path=w["attitude_path"],
                           plant_params=plant, disturbance=dist, out_dir=None, **w["sim_kwargs"])
            m = run_metrics(res.rows, res.summary)
        except Exception as exc:  # one bad run must not kill the study; it is reported as failed
            m = run_metrics([], {"completed": False, "reason": f"error: {type(exc).__name__}: {exc}"})
        m["wall_s"] = time.perf_counter() - t0
        out[ctrl] = m
    return out


# ---------------------------------------------------------------------------------------------
# statistics


def bootstrap_ci(d: np.ndarray, rng: np.random.Generator, n: int = BOOTSTRAP_RESAMPLES,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean of `d`."""
    if len(d) == 0:
        return (math.nan, math.nan)
    idx = rng.integers(0, len(d), size=(n, len(d)))
    means = d[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return (float(lo), float(hi))


def _stats(x: list[float | None]) -> dict[str, Any]:
    a = np.array([v for v in x if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"n": 0, "mean": None, "std": None, "median": None, "min": None, "max": None}
    return {"n": int(a.size), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())}


METRICS = ("l2_err_m_s05", "err_max_m", "err_rms_m", "load_rms_jerk_m_s3", "uav_rms_jerk_m_s3")


def paired(runs: Sequence[dict[str, Any]], a: str, b: str, metric: str,
           rng: np.random.Generator) -> dict[str, Any]:
    """Paired comparison of `metric` (lower is better) between controllers a and b."""
    pairs = [(r[a][metric], r[b][metric]) for r in runs
             if r[a][metric] is not None and r[b][metric] is not None]
    d = np.array([x - y for x, y in pairs], dtype=float)
    lo, hi = bootstrap_ci(d, rng)
    return {
        "metric": metric,
        "n_pairs": len(pairs),
        f"{a}_better": int(np.sum(d < 0)),
        f"{b}_better": int(np.sum(d > 0)),
        "ties": int(np.sum(d == 0)),
        "mean_diff": float(d.mean()) if d.size else None,
        "diff": f"{a} - {b}",
        "ci95_mean_diff": [lo, hi] if d.size else None,
    }


def aggregate(runs: list[dict[str, Any]], controllers: Sequence[str], seed: int) -> dict[str, Any]:
    """Per-controller statistics, mean series over time, paired comparisons."""
    per: dict[str, Any] = {}
    series: dict[str, Any] = {}
    lengths = [len(r[c]["_series"]["err_norm"]) for r in runs for c in controllers if "_series" in r[c]]
    n_t = min(lengths) if lengths else 0
    dt = next((r[c]["_series"]["dt"] for r in runs for c in controllers if "_series" in r[c]), 0.0)
    series["t_s"] = (np.arange(n_t) * dt).tolist()
    for c in controllers:
        per[c] = {
            "completed": int(sum(1 for r in runs if r[c]["completed"])),
            "runs": len(runs),
            **{m: _stats([r[c][m] for r in runs]) for m in METRICS},
        }
        with_series = [r[c]["_series"] for r in runs if "_series" in r[c]]
        if with_series and n_t:
            e = np.stack([s["err_norm"][:n_t] for s in with_series])
            v = np.stack([s["load_speed"][:n_t] for s in with_series])
            series[c] = {
                "err_norm_mean_m": np.nanmean(e, axis=0).tolist(),
                "err_norm_std_m": np.nanstd(e, axis=0).tolist(),
                "load_speed_mean_m_s": np.nanmean(v, axis=0).tolist(),
                "load_speed_std_m_s": np.nanstd(v, axis=0).tolist(),
            }
            if "ref_speed_m_s" not in series:
                series["ref_speed_m_s"] = with_series[0]["ref_speed"][:n_t].tolist()
        else:
            series[c] = {"err_norm_mean_m": [], "err_norm_std_m": [], "load_speed_mean_m_s": [],
                         "load_speed_std_m_s": []}
    comparisons = []
    boot_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0xB007])))
    for i, a in enumerate(controllers):
        for b in controllers[i + 1:]:
            for m in METRICS:
                comparisons.append(paired(runs, a, b, m, boot_rng))
    return {"per_controller": per, "series": series, "paired": comparisons}


# ---------------------------------------------------------------------------------------------
# the study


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
    progress: Callable[[int], None] | None = None,
    sim_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the study; returns the `montecarlo.json` content (also written to `out_dir`).
    `seed` None takes the mission's `sim.seed`."""
    import json

    from companion.logs.runlog import _clean_json

    if runs < 1:
        raise ValueError("runs must be >= 1")
    if workers < 1:
        raise ValueError("workers must be >= 1")
    controllers = tuple(controllers)
    sim_kwargs = dict(sim_kwargs or {})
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
    sim_kwargs.setdefault("physics_dt_s", physics_dt_s)
    sim_kwargs.setdefault("stop_after_mode", MC_STOP_AFTER)
    sim_kwargs.setdefault("stop_on_abort", True)
    sim_kwargs.setdefault("row_fn", mc_row)
    dm = mission.montecarlo.disturbance
    wall0 = time.perf_counter()
    initargs = (mission, controllers, seed, runs, snr_db, attitude_path, sim_kwargs)
    results: list[dict[str, Any]] = []
    interrupted = False
    try:
        if workers == 1:
            _init_worker(*initargs)
            for i in range(runs):
                results.append(one_run(i))
                if progress:
                    progress(1)
        else:
            # load/compile the plant's numba kernels once here, so forked workers inherit them
            from companion.offline.simulate import simulate

            simulate(mission, controllers[0], seed=0, attitude_path=attitude_path,
                     physics_dt_s=sim_kwargs["physics_dt_s"], max_time_s=0.02)
            methods = mp.get_all_start_methods()
            ctx = mp.get_context("fork" if "fork" in methods else "spawn")
            with ctx.Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
                # imap keeps run order, so an interrupted study holds runs 0..k-1: a reproducible prefix
                for r in pool.imap(one_run, range(runs), chunksize=1):
                    results.append(r)
                    if progress:
                        progress(1)
    except KeyboardInterrupt:
        # keep what finished: the partial study is written below, then the interrupt goes on
        if not results:
            raise
        interrupted = True
        log.warning("Monte Carlo interrupted after %d of %d runs; writing the partial study",
                    len(results), runs)
    results.sort(key=lambda r: r["run"])
    wall = time.perf_counter() - wall0
    agg = aggregate(results, controllers, seed)
    public_runs = [{k: ({kk: vv for kk, vv in v.items() if kk != "_series"} if isinstance(v, dict) else v)
                    for k, v in r.items()} for r in results]
    out: dict[str, Any] = {
        "mission": getattr(mission, "name", None),
        "runs": runs,
        "controllers": list(controllers),
        "seed": seed,
        "workers": workers,
        "snr_db": snr_db,
        "attitude_path": attitude_path,
        "sim_kwargs": {k: (v if isinstance(v, int | float | str | bool) else getattr(v, "__name__", str(v)))
                       for k, v in sim_kwargs.items()},
        "disturbance": {"model": dm.model, "force_sigma_n": dm.force_sigma_n,
                        "torque_sigma_nm": dm.torque_sigma_nm, "tau_s": dm.tau_s,
                        "on": "UAV force (ENU) and torque (FLU), same draws for every controller"},
        "perturbed": list(mission.montecarlo.perturb),
        "parameter_model": "plant x + N(0, (|x|·10^(−snr_db/20))²) for each perturbed parameter "
                           "(J_v per diagonal entry); controllers keep the nominal values",
        "wall_time_s": wall,
        "interrupted": interrupted,
        "runs_finished": len(results),
        **agg,
        "runs_detail": public_runs,
    }
    # keep "runs" the count; plots want the per-run list under "runs"
    out = _clean_json(out)
    out["figures"] = []
    if out_dir is not None:
        od = Path(out_dir)
        od.mkdir(parents=True, exist_ok=True)
        tmp = od / (MONTECARLO_JSON + ".tmp")
        tmp.write_text(json.dumps(out, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        tmp.replace(od / MONTECARLO_JSON)
        if plots:
            try:
                from companion.logs.plots import plot_montecarlo

                out["figures"] = [str(p) for p in plot_montecarlo({**out, "runs": out["runs_detail"]}, od)]
            except Exception as exc:
                log.warning("Monte Carlo plots failed: %s", exc)
    if interrupted:
        raise KeyboardInterrupt
    return out
