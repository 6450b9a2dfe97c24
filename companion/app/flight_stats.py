"""The flight's statistics for summary.json: control rate, latencies, missed cycles, setpoints,
thrust saturations, telemetry rates, what the vehicle did after the exit, the failsafe.
"""

from __future__ import annotations

import itertools
import statistics
from typing import Any

from companion.app.app_state import AppState


def flight_stats(app: AppState) -> dict[str, Any]:
    lat = sorted(app.samples.latencies_us)
    out: dict[str, Any] = {
        "control_rate_hz": app.opts.rate_hz,
        "lockstep": app.trigger.lockstep,
        "steps": app.samples.steps,
        "missed_cycles": app.samples.missed_cycles,
        "setpoints_sent": app.backend.sent_setpoints,
        "thrust_saturations": app.mapper.saturation_count,
        "mpc_thr_hover": app.mapper.thr_hover,
        "thr_hover_source": app.hover_source,
        "intake_rejected": app.intake.rejected,
        "load_rejected": dict(app.intake.load_rejected),
    }
    if app.link_setup is not None:
        out["telemetry_rates"] = app.link_setup.as_dict()
    if lat:
        out["latency_us_median"] = statistics.median(lat)
        out["latency_us_p99"] = _p99(lat)
        if app.samples.send_done_us:
            sd = sorted(app.samples.send_done_us)
            out["send_done_us_median"] = statistics.median(sd)
            out["send_done_us_p99"] = _p99(sd)
        comp = sorted(app.samples.compute_us)
        out["compute_us_median"] = statistics.median(comp)
        out["compute_us_p99"] = _p99(comp)
    sp = app.samples.mission_sp_times
    if len(sp) > 10 and sp[-1] > sp[0]:
        out["achieved_rate_hz"] = (len(sp) - 1) / (sp[-1] - sp[0])  # wall clock, mission only
        gaps = [b - a for a, b in itertools.pairwise(sp)]
        out["max_gap_ms"] = max(gaps) * 1000
    if app.outcome.vehicle_after_exit:
        out["vehicle_after_exit"] = list(app.outcome.vehicle_after_exit)
    t0 = app.samples.t0_mission_s
    if t0 is not None and app.samples.mission_steps > 10 and app.samples.t_last_mission_s > t0:
        # steps per second of the vehicle's clock: what the controller got, in real time
        # and in lockstep alike (achieved_rate_hz above is per wall second)
        out["control_rate_vehicle_hz"] = (app.samples.mission_steps - 1) / (app.samples.t_last_mission_s - t0)
    if app.outcome.trip is not None:
        out["failsafe"] = {
            "kind": app.outcome.trip.kind,
            "reason": app.outcome.trip.reason,
            "action": app.outcome.trip.action,
        }
    return out


def _p99(ascending: list[float]) -> float:
    return ascending[min(len(ascending) - 1, int(0.99 * len(ascending)))]
