"""Sweeps: a grid of mission variants × the same Monte Carlo draws.

`--sweep KEY=V1,V2,...` (repeatable; the grid is their Cartesian product, the first flag
varying slowest). KEY is a dotted path into the mission file, list items by index:
`controller.dq.k_pl.real[2]`, `phases.raise.duration_s`, `montecarlo.disturbance.force_sigma_n`.
A number given for a 3-vector sets all three entries. Under `controller.dq` / `controller.geometric`
the path starts from the resolved gains of that family, so one gain entry can be swept while the
others keep their values (the geometric gains stay matched to the DQ ones unless a geometric key
is swept). Each variant is re-read by companion.mission.load.mission_from_text, so a bad key or
value is its one line, prefixed with the sweep flag.

Every grid point runs the same run indices with the same seed, so run i meets the same plant
noise and disturbance at every point (unless the swept key changes the nominal plant itself),
and points are compared run by run (statistics.compare_points).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from companion.offline.montecarlo.store import MonteCarloError

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


@dataclass(frozen=True)
class SweepAxis:
    key: str
    path: tuple[str | int, ...]
    values: tuple[Any, ...]


def _scalar(text: str) -> Any:
    v = yaml.safe_load(text)
    return text if v is None else v


def parse_sweep(text: str) -> SweepAxis:
    """`KEY=V1,V2,...` → a SweepAxis; a malformed flag is one line naming it."""
    key, sep, vals = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise MonteCarloError(f"expected KEY=V1,V2,... (e.g. controller.dq.k_pl.real[2]=20,30), got {text!r}",
                              field="--sweep")
    path = tuple(m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _PART.finditer(key))
    if not path or "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".") != key:
        raise MonteCarloError(f"{key!r} is not a dotted mission path", field=f"--sweep {key}")
    values = tuple(_scalar(v.strip()) for v in vals.split(",") if v.strip())
    if not values:
        raise MonteCarloError("no values after '='", field=f"--sweep {key}")
    if len(set(map(repr, values))) != len(values):
        raise MonteCarloError("a value is listed twice", field=f"--sweep {key}")
    return SweepAxis(key, path, values)


def grid(axes: Sequence[SweepAxis]) -> list[tuple[tuple[SweepAxis, Any], ...]]:
    """The Cartesian product of the axes: [((axis, value), ...), ...]."""
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise MonteCarloError("swept twice", field=f"--sweep {dup}")
    return [tuple(zip(axes, combo)) for combo in itertools.product(*(a.values for a in axes))]


def point_label(point: Sequence[tuple[SweepAxis, Any]]) -> str:
    return ", ".join(f"{a.key}={v}" for a, v in point)


def _set(doc: dict[str, Any], axis: SweepAxis, value: Any, mission: Any) -> None:
    path = axis.path
    if (len(path) >= 3 and path[0] == "controller" and path[1] in ("dq", "geometric")):
        ctl = doc.setdefault("controller", {}) or {}
        doc["controller"] = ctl
        if not isinstance(ctl.get(path[1]), dict):
            ctl[path[1]] = copy.deepcopy(mission.controller.gains_for(path[1]))
    cur: Any = doc
    for n, p in enumerate(path[:-1]):
        nxt_default: Any = [] if isinstance(path[n + 1], int) else {}
        if isinstance(p, int):
            if not isinstance(cur, list) or not 0 <= p < len(cur):
                raise MonteCarloError(f"no list item [{p}] here", field=f"--sweep {axis.key}")
            cur = cur[p]
        else:
            if not isinstance(cur, dict):
                raise MonteCarloError(f"{p!r} is not inside a mapping", field=f"--sweep {axis.key}")
            if cur.get(p) is None:
                cur[p] = nxt_default
            cur = cur[p]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(cur, list) or not 0 <= last < len(cur):
            raise MonteCarloError(f"no list item [{last}] here", field=f"--sweep {axis.key}")
        cur[last] = value
        return
    if not isinstance(cur, dict):
        raise MonteCarloError(f"{last!r} is not inside a mapping", field=f"--sweep {axis.key}")
    old = cur.get(last)
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if isinstance(old, list) and len(old) == 3 and number:
        value = [value] * 3
    cur[last] = value


def mission_variant(mission: Any, point: Sequence[tuple[SweepAxis, Any]]) -> Any:
    """The mission with the point's values set, validated by the mission loader; a bad key or
    value is a MonteCarloError naming the sweep flag."""
    from companion.mission.load import MissionError, mission_from_text

    src = Path(mission.source)
    try:
        doc = yaml.safe_load(src.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise MonteCarloError(f"cannot re-read the mission for a sweep: {exc}", file=str(src)) from None
    for axis, value in point:
        _set(doc, axis, value, mission)
    text = yaml.safe_dump(doc, sort_keys=False)
    try:
        variant = mission_from_text(text, str(src), src.resolve().parent)
    except MissionError as exc:
        bad = exc.field or ""  # the loader names the swept field, or a section around it
        key = next((a.key for a, _ in point
                    if bad.startswith(a.key.split("[")[0]) or a.key.split("[")[0].startswith(bad)), None)
        flag = f"--sweep {key}" if key else f"--sweep ({point_label(point)})"
        raise MonteCarloError(f"{exc.field}: {exc.message}", field=flag) from None
    # keep what the command line set on the base mission (seed, attitude path)
    return dataclasses.replace(variant, sim=dataclasses.replace(
        variant.sim, seed=mission.sim.seed, attitude_path=mission.sim.attitude_path))


SWEEP_JSON = "sweep.json"


def sweep_study(mission: Any, axes: Sequence[SweepAxis], out_dir: Path | str | None, *,
                engine: Any, point_progress: Any = None, **study_kw: Any) -> dict[str, Any]:
    """Every grid point's study (each in `out_dir/point-KK/`, resumable point by point) on one
    open engine, then the paired comparisons of each point against the first on the same runs;
    returns (and writes to `out_dir/sweep.json`) the grid, each point's summary and the
    comparisons. `point_progress(k, label)` gives the progress callback of point k."""
    from companion.offline.montecarlo.statistics import compare_points
    from companion.offline.montecarlo.study import montecarlo, write_json

    points = grid(axes)
    variants = [mission_variant(mission, p) for p in points]  # every bad key before any run
    od = Path(out_dir) if out_dir is not None else None
    results: list[dict[str, Any]] = []
    per_runs: list[tuple[str, list[dict[str, Any]]]] = []
    for k, (point, variant) in enumerate(zip(points, variants)):
        label = point_label(point)
        pdir = od / f"point-{k:02d}" if od is not None else None
        prog = point_progress(k, label) if point_progress is not None else None
        res = montecarlo(variant, out_dir=pdir, engine=engine, progress=prog, **study_kw)
        res["sweep_point"] = {a.key: v for a, v in point}
        results.append(res)
        per_runs.append((label, res["runs_detail"]))
    seed = results[0]["seed"]
    controllers = results[0]["controllers"]
    out = {
        "mission": getattr(mission, "name", None),
        "axes": [{"key": a.key, "values": list(a.values)} for a in axes],
        "points": [{"index": k, "label": point_label(p), "values": {a.key: v for a, v in p},
                    "dir": (f"point-{k:02d}" if od is not None else None),
                    "per_controller": r["per_controller"], "wall_time_s": r["wall_time_s"]}
                   for k, (p, r) in enumerate(zip(points, results))],
        "paired_across_points": compare_points(per_runs, controllers, seed),
    }
    if od is not None:
        from companion.logs.summary import clean_json

        write_json(od / SWEEP_JSON, clean_json(out))
    out["results"] = results
    return out
