"""Statistics across runs: per-controller summaries, mean series over time, and paired
comparisons (runs where each side is better, mean difference with a seeded percentile bootstrap
95 % CI) between controllers on the same draws and between sweep points on the same draws. Pure."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.offline.montecarlo.metrics import METRICS

BOOTSTRAP_RESAMPLES = 10_000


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


def compare_points(points: Sequence[tuple[str, Sequence[dict[str, Any]]]], controllers: Sequence[str],
                   seed: int) -> list[dict[str, Any]]:
    """Paired comparisons across sweep points on the same draws: for each controller and metric,
    the first point (the baseline) against every other one, run by run (run i of every point
    draws the same plant noise and disturbance). `points` is [(label, runs), ...]; sides are
    named p0 (the baseline) and pK."""
    out: list[dict[str, Any]] = []
    boot_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0x5EE9])))
    if len(points) < 2:
        return out
    base_label, base_runs = points[0]
    by_run = {r["run"]: r for r in base_runs}
    for k, (label, runs) in enumerate(points[1:], start=1):
        for c in controllers:
            joined = [{"p0": by_run[r["run"]][c], f"p{k}": r[c]} for r in runs if r["run"] in by_run]
            for m in METRICS:
                cmp = paired(joined, "p0", f"p{k}", m, boot_rng)
                out.append({"controller": c, "baseline": base_label, "point": label, **cmp})
    return out
