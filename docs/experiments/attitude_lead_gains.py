"""paper_sim1 on the stand-in with MC_ROLL_P = MC_PITCH_P = K for the inner loop and the lead
(the table of docs/fly.md):

    python docs/experiments/attitude_lead_gains.py 4,6.5,12 designed,lead,none

modes: lead (the setpoint-rate lead, now), designed (the controllers' designed feed-forward
through attitude_lead, the code before the fix), none. One line per run: K, mode, completed,
reason, Track load error RMS / max (m), sim time at the end (s)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from companion.flight.step import StepOutput
from companion.link import boundary as bd
from companion.logs.summary import track_metrics
from companion.mission.load import load_mission
from companion.offline.closed_loop import build_closed_loop, run_generators
from companion.offline.loop import run_loop
from companion.offline.measure import cargo_state_from_plant

MISSION = Path(__file__).resolve().parents[2] / "config" / "missions" / "paper_sim1.yaml"


def run(k: float, mode: str) -> tuple[object, ...]:
    m = load_mission(MISSION)
    b = build_closed_loop(m, controller=None, plant_params=None, disturbance=None,
                          rng=run_generators(int(m.sim.seed))["plant"], attitude_path="inner_loop",
                          physics_dt_s=None)
    inner = b.actuator.inner  # type: ignore[attr-defined]
    inner.gains = dataclasses.replace(inner.gains, MC_ROLL_P=k, MC_PITCH_P=k)
    st = b.stepper
    st.lead_gains = (k, k, float(inner.gains.MC_YAW_P))
    if mode == "designed":
        st.rate_ff = "none"
        plain = st.step

        def designed(state):  # type: ignore[no-untyped-def]
            out = plain(state)
            c = out.mode_step.command
            q = bd.attitude_lead(bd.normalize_quat(c.quat_wxyz), c.body_rate_ff_flu_rad_s, st.lead_gains)
            sp = bd.attitude_target_from_command(dataclasses.replace(c, quat_wxyz=q), st.mapper)
            return StepOutput(out.mode_step, sp, out.transitions)

        st.step = designed  # type: ignore[method-assign]
    else:
        st.rate_ff = mode  # type: ignore[assignment]

    def measure():  # type: ignore[no-untyped-def]
        return cargo_state_from_plant(b.plant.state)

    out = run_loop(st, b.actuator, measure, control_dt_s=b.control_dt_s, max_time_s=b.max_time_s)
    tr = track_metrics(out.rows)
    rms, mx = tr.get("load_pos_err_rms_m"), tr.get("load_pos_err_max_m")
    return (k, mode, out.completed, out.reason[:50], None if rms is None else round(rms, 4),
            None if mx is None else round(mx, 4), round(out.t_end_s, 1))


if __name__ == "__main__":
    for k in (float(x) for x in sys.argv[1].split(",")):
        for mode in sys.argv[2].split(","):
            sys.stdout.write(" ".join(map(str, run(k, mode))) + "\n")
            sys.stdout.flush()
