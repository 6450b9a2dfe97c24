"""The flight's statistics for summary.json: control rate, latencies, missed cycles, setpoints,
thrust saturations, telemetry rates, what the vehicle did after the exit, the failsafe.
"""

from __future__ import annotations

import itertools
import statistics
from typing import Any

from companion.app.app_state import AppState


class FlightStats(AppState):
    def stats(self) -> dict[str, Any]:
        lat = sorted(self.latencies_us)
        out: dict[str, Any] = {
            "control_rate_hz": self.opts.rate_hz,
            "lockstep": self.lockstep,
            "steps": self.steps,
            "missed_cycles": self.missed_cycles,
            "setpoints_sent": self.backend.sent_setpoints,
            "thrust_saturations": self.mapper.saturation_count,
            "mpc_thr_hover": self.mapper.thr_hover,
            "thr_hover_source": self.hover_source,
            "intake_rejected": self.intake.rejected,
            "load_rejected": dict(self.intake.load_rejected),
        }
        if self.link_setup is not None:
            out["telemetry_rates"] = self.link_setup.as_dict()
        if lat:
            out["latency_us_median"] = statistics.median(lat)
            out["latency_us_p99"] = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
            if self.send_done_us:
                sd = sorted(self.send_done_us)
                out["send_done_us_median"] = statistics.median(sd)
                out["send_done_us_p99"] = sd[min(len(sd) - 1, int(0.99 * len(sd)))]
            comp = sorted(self.compute_us)
            out["compute_us_median"] = statistics.median(comp)
            out["compute_us_p99"] = comp[min(len(comp) - 1, int(0.99 * len(comp)))]
        sp = self.mission_sp_times
        if len(sp) > 10 and sp[-1] > sp[0]:
            out["achieved_rate_hz"] = (len(sp) - 1) / (sp[-1] - sp[0])  # wall clock, mission only
            gaps = [b - a for a, b in itertools.pairwise(sp)]
            out["max_gap_ms"] = max(gaps) * 1000
        if self.vehicle_after_exit:
            out["vehicle_after_exit"] = list(self.vehicle_after_exit)
        t0 = self._t0_mission_s
        if t0 is not None and self._mission_steps > 10 and self._t_last_mission_s > t0:
            # steps per second of the vehicle's clock: what the controller got, in real time
            # and in lockstep alike (achieved_rate_hz above is per wall second)
            out["control_rate_vehicle_hz"] = (self._mission_steps - 1) / (self._t_last_mission_s - t0)
        if self._trip is not None:
            out["failsafe"] = {
                "kind": self._trip.kind,
                "reason": self._trip.reason,
                "action": self._trip.action,
            }
        return out
