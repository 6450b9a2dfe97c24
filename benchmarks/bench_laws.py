"""Per-call cost of the controllers' `update` as the mode machine calls it, in the closed loop.

    python benchmarks/bench_laws.py [--repeat 3] [--before REF [--rounds 2]]

Each configuration (controller family × integral action off / momentum observer / integral on
x, y × preview, on the inner-loop path, and DQ on the torque path) flies paper_sim1 once per
repeat with its pose and load controllers' `update` wrapped by a timer: the thread's CPU clock,
so the time the process spends descheduled on a shared machine is not counted, less the clock's
own cost (calibrated in the same run); each figure its best repeat. Printed per configuration: µs
per `update` call (pose and load calls together), the controllers' share of the closed loop's CPU
time, and a digest of every command (all fields and the debug dict, as float bits) and of the
final plant state: equal digests on two trees mean the controllers and hence the closed loop are
bit-identical. With `--before REF` the same harness runs on the commit REF (git archive into a
temporary directory, a fresh process per tree, alternately `--rounds` times) and the table adds
after / before per figure and whether the digests agree.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import struct
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
MISSION = REPO / "config" / "missions" / "paper_sim1.yaml"

# name → (family, lines added under `controller:`, attitude path)
CONFIGS: dict[str, tuple[str, str, str]] = {
    "dq": ("dq", "estimation: false", "inner_loop"),
    "dq +observer": ("dq", "estimation: true", "inner_loop"),
    "dq +integral": ("dq", "estimation: {observer_rad_s: 0.0}", "inner_loop"),
    "dq +preview": ("dq", "estimation: false\n  preview: {horizon_s: 0.4}", "inner_loop"),
    "dq +observer +preview": ("dq", "estimation: true\n  preview: {horizon_s: 0.4}", "inner_loop"),
    "dq +observer torque": ("dq", "estimation: true", "torque"),
    "geometric": ("geometric", "estimation: false", "inner_loop"),
    "geometric +observer": ("geometric", "estimation: true", "inner_loop"),
    "geometric +integral": ("geometric", "estimation: {observer_rad_s: 0.0}", "inner_loop"),
    "geometric +observer +preview": ("geometric", "estimation: true\n  preview: {horizon_s: 0.4}",
                                     "inner_loop"),
}


def _mission(extra: str) -> Any:
    from companion.mission.load import mission_from_text

    text = MISSION.read_text(encoding="utf-8")
    head = "controller:\n  type: dq\n"
    assert head in text, "paper_sim1.yaml's controller section changed"
    return mission_from_text(text.replace(head, head + "  " + extra + "\n"), str(MISSION), MISSION.parent)


def _digest(commands: list[Any], final: Any) -> str:
    h = hashlib.sha256()
    for c in commands:
        h.update(struct.pack("<11d", *c.quat_wxyz, c.thrust_n, *c.body_rate_ff_flu_rad_s, *c.torque_flu_nm))
        for k in sorted(c.debug):
            h.update(k.encode())
            h.update(struct.pack("<d", c.debug[k]))
    h.update(repr(final).encode())
    return h.hexdigest()[:16]


def _fly_once(mission: Any, kind: str, path: str) -> tuple[float, float, int, str]:
    """(controllers' seconds, closed-loop seconds, update calls, digest) of one run."""
    from companion.offline.closed_loop import build_closed_loop, run_generators
    from companion.offline.measure import cargo_state_from_kinematics

    built = build_closed_loop(mission, controller=kind, plant_params=None, disturbance=None,
                              rng=run_generators(0)["plant"], attitude_path=path)
    stepper, plant, act = built.stepper, built.plant, built.actuator
    cs = stepper.machine.controllers
    pc = time.thread_time
    spent = [0.0]
    commands: list[Any] = []
    for c in (cs.pose, cs.load):
        update = c.update

        def timed(state: Any, ref: Any, _u: Any = update) -> Any:
            t0 = pc()
            out = _u(state, ref)
            spent[0] += pc() - t0
            commands.append(out)
            return out

        c.update = timed  # type: ignore[method-assign]
    step, apply, dt = stepper.step, act.apply, built.control_dt_s
    t0 = pc()
    for _ in range(round(built.max_time_s / dt)):
        out = step(cargo_state_from_kinematics(plant.kinematics))
        if out.mode_step.done:
            break
        apply(out, dt)
    loop_s = pc() - t0
    n = len(commands)
    final = cargo_state_from_kinematics(plant.kinematics)
    return spent[0] - n * _clock_cost(), loop_s, n, _digest(commands, final)


_CLOCK: list[float] = []


def _clock_cost() -> float:
    """Seconds one `thread_time()` reading adds to a timed section (the median of back-to-back
    readings, measured once)."""
    if not _CLOCK:
        pc = time.thread_time
        gaps = []
        for _ in range(20001):
            t0 = pc()
            gaps.append(pc() - t0)
        _CLOCK.append(sorted(gaps)[len(gaps) // 2])
    return _CLOCK[0]


def measure(repeat: int) -> dict[str, dict[str, Any]]:
    from companion.control.kernels import warm_up

    warm_up()
    missions = {name: _mission(extra) for name, (_k, extra, _p) in CONFIGS.items()}
    for name, (kind, _e, path) in CONFIGS.items():  # first flight: imports, caches
        _fly_once(missions[name], kind, path)
    best: dict[str, dict[str, Any]] = {}
    for _ in range(repeat):  # interleaved: the machine's load changes by the second
        for name, (kind, _e, path) in CONFIGS.items():
            ctl_s, loop_s, n, dig = _fly_once(missions[name], kind, path)
            prev = best.get(name)
            if prev is not None and prev["digest"] != dig:
                raise SystemExit(f"{name}: the run is not deterministic ({prev['digest']} then {dig})")
            if prev is None:
                best[name] = {"ctl_s": ctl_s, "loop_s": loop_s, "calls": n, "digest": dig}
            else:  # each figure its best repeat
                prev["ctl_s"], prev["loop_s"] = min(prev["ctl_s"], ctl_s), min(prev["loop_s"], loop_s)
    for f in best.values():
        f["us_per_call"] = f["ctl_s"] / f["calls"] * 1e6
        f["share"] = f["ctl_s"] / f["loop_s"]
    return best


def _print(figs: dict[str, dict[str, Any]]) -> None:
    print("| configuration | update calls | µs per update | controllers' share of the loop | digest |")
    print("|---|---:|---:|---:|---|")
    for name, f in figs.items():
        print(f"| {name} | {f['calls']} | {f['us_per_call']:.1f} | {100 * f['share']:.1f} % "
              f"| {f['digest']} |")


def _before_after(ref: str, rounds: int, repeat: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        archive = subprocess.run(["git", "archive", ref], cwd=REPO, check=True, capture_output=True,
                                 timeout=120).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tf:
            tf.extractall(before, filter="data")
        runs: dict[str, list[dict[str, dict[str, Any]]]] = {"before": [], "after": []}
        for r in range(rounds):
            for name, tree in (("before", before), ("after", REPO)):
                out = Path(tmp) / f"{name}-{r}.json"
                env = {**os.environ, "PYTHONPATH": str(tree)}
                # this harness (it reads the tree's mission file) with the tree's companion package
                subprocess.run([sys.executable, str(Path(__file__).resolve()), "--repeat", str(repeat),
                                "--json", str(out), "--mission", str(tree / MISSION.relative_to(REPO))],
                               cwd=tree, env=env, check=True, timeout=3600)
                runs[name].append(json.loads(out.read_text()))
    best = {side: {k: {**rs[0][k], "ctl_s": min(r[k]["ctl_s"] for r in rs),
                           "loop_s": min(r[k]["loop_s"] for r in rs)} for k in rs[0]}
            for side, rs in runs.items()}
    for side in best.values():
        for f in side.values():
            f["us_per_call"] = f["ctl_s"] / f["calls"] * 1e6
            f["share"] = f["ctl_s"] / f["loop_s"]
    print(f"\nbefore = {ref}, after = this tree; best of {rounds} round(s) × {repeat} repeat(s), "
          f"load average now {os.getloadavg()[0]:.1f}\n")
    print("| configuration | µs per update before | after | after / before | share of the loop before "
          "| after | digests |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for k, a in best["after"].items():
        b = best["before"][k]
        same = "equal" if a["digest"] == b["digest"] else f"DIFFER {b['digest']} {a['digest']}"
        print(f"| {k} | {b['us_per_call']:.1f} | {a['us_per_call']:.1f} | "
              f"{a['us_per_call'] / b['us_per_call']:.2f} | {100 * b['share']:.1f} % | "
              f"{100 * a['share']:.1f} % | {same} |")


def main(argv: list[str] | None = None) -> int:
    global MISSION
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each configuration (best counts)")
    ap.add_argument("--before", default=None, help="a git commit to measure beside this tree")
    ap.add_argument("--rounds", type=int, default=2, help="with --before: rounds of each tree")
    ap.add_argument("--mission", default=None, help=argparse.SUPPRESS)  # the tree's paper_sim1
    ap.add_argument("--json", default=None, help=argparse.SUPPRESS)  # the figures, for --before
    args = ap.parse_args(argv if argv is not None else [])
    if args.mission:
        MISSION = Path(args.mission)
    if args.before:
        _before_after(args.before, args.rounds, args.repeat)
        return 0
    figs = measure(args.repeat)
    if args.json:
        Path(args.json).write_text(json.dumps(figs))
    print(f"load average {os.getloadavg()[0]:.1f}")
    _print(figs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
