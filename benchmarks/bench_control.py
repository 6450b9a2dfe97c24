"""Controller step time: median µs per `update` (control law + attitude extraction + rate
feed-forward + attitude law), DQ and geometric side by side, on a set of realistic taut/slack
states. Run: `python benchmarks/bench_control.py` (target: DQ ≤ 20 µs median)."""

from __future__ import annotations

import math
import statistics
import sys
import timeit

import numpy as np

from companion.control.factory import make_controller_set
from companion.dq import Quaternion
from companion.state import CargoParams, CargoState, Reference

N_STATES = 64
NUMBER = 20
REPEAT = 51


def _cases(seed: int = 0) -> list[tuple[CargoState, Reference, Reference]]:
    rng = np.random.default_rng(seed)
    p = CargoParams()
    out = []
    for _ in range(N_STATES):
        tl = rng.normal(size=3) + np.array([0, 0, 2.0])
        q = rng.normal(size=3) * 0.2 + np.array([0, 0, 1.0])
        q /= np.linalg.norm(q)
        dq = rng.normal(size=3) * 0.3
        dq -= (dq @ q) * q
        vl = rng.normal(size=3) * 0.5
        axis = rng.normal(size=3)
        att = Quaternion.from_axis_angle(tuple(axis / np.linalg.norm(axis)), float(rng.uniform(0, 0.4)))
        tv = tl + p.cable_length_m * q
        st = CargoState(
            0.0, tuple(map(float, tv)), tuple(map(float, vl + p.cable_length_m * dq)), tuple(att),
            tuple(map(float, rng.normal(size=3) * 0.3)), tuple(map(float, tl)), tuple(map(float, vl)),
        )

        def ref(target: str, base: np.ndarray) -> Reference:
            r = [tuple(map(float, rng.normal(size=3) * s)) for s in (0.1, 0.5, 0.5, 1.0, 1.0)]
            pos = tuple(float(base[i] + r[0][i]) for i in range(3))
            return Reference(0.0, pos, r[1], r[2], r[3], r[4], yaw_rad=float(rng.uniform(-math.pi, math.pi)),
                             yaw_rate_rad_s=0.1, target=target)

        out.append((st, ref("uav", tv), ref("load", tl)))
    return out


def bench(kind: str, role: str, cases) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """(median, min) over REPEAT timings of NUMBER passes over the states, µs per update. The
    median is the figure of merit; the min shows the cost on an unloaded core (the machine is
    shared, so the median moves with the other load)."""
    ctl = getattr(make_controller_set(kind, CargoParams(), None), role)
    pairs = [(st, ru if role == "pose" else rl) for st, ru, rl in cases]
    upd = ctl.update

    def run() -> None:
        for st, ref in pairs:
            upd(st, ref)

    times = timeit.repeat(run, number=NUMBER, repeat=REPEAT)
    per_call = [t / (NUMBER * len(pairs)) * 1e6 for t in times]
    return statistics.median(per_call), min(per_call)


def main(argv: list[str] | None = None) -> int:
    cases = _cases()
    print(f"controller step: {REPEAT} repeats x {NUMBER} passes x {N_STATES} states, µs per update")
    print(f"{'role':<6} {'dq median':>10} {'dq min':>8} {'geo median':>11} {'geo min':>8} {'geo/dq':>7}")
    results = {}
    for role in ("load", "pose"):
        dq = bench("dq", role, cases)
        try:
            geo = bench("geometric", role, cases)
        except ImportError:
            geo = (float("nan"), float("nan"))
        results[role] = (dq, geo)
        print(f"{role:<6} {dq[0]:10.2f} {dq[1]:8.2f} {geo[0]:11.2f} {geo[1]:8.2f} {geo[0] / dq[0]:7.2f}")
    ok = all(v[0][0] <= 20.0 for v in results.values())
    print(f"target DQ <= 20 µs median: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
