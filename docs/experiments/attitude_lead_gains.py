"""paper_sim1 on the stand-in with MC_ROLL_P = MC_PITCH_P = K for the inner loop and the lead
(the table of docs/fly.md: `python docs/experiments/attitude_lead_gains.py 4,6.5,12 designed,lead,none`).
modes: lead (setpoint-rate lead), designed (the controller's designed feed-forward through
attitude_lead, the code before the fix), none."""
import dataclasses
import sys
import time

from companion.flight.step import StepOutput
from companion.link import boundary as bd
from companion.logs.runlog import compute_summary
from companion.mission.load import load_mission
from companion.offline.simulate import (
    MeasurementNoise,
    _rngs,
    add_noise,
    build_closed_loop,
    cargo_state_from_plant,
    run_loop,
)


def run(k, mode, mission_path="config/missions/paper_sim1.yaml", noise=None):
    m = load_mission(mission_path)
    rng = _rngs(int(m.sim.seed))
    b = build_closed_loop(m, controller=None, plant_params=None, disturbance=None, rng=rng["plant"], attitude_path="attitude", physics_dt_s=None)
    inner = b.actuator.inner
    inner.gains = dataclasses.replace(inner.gains, MC_ROLL_P=k, MC_PITCH_P=k)
    g = inner.gains
    st = b.stepper
    st.lead_gains = (g.MC_ROLL_P, g.MC_PITCH_P, g.MC_YAW_P)
    if mode == "designed":
        st.rate_ff = "none"
        orig = st.step
        def step(state):
            out = orig(state)
            c = out.mode_step.command
            q = bd.attitude_lead(bd.normalize_quat(c.quat_wxyz), c.body_rate_ff_flu_rad_s, st.lead_gains)
            sp = bd.attitude_target_from_command(dataclasses.replace(c, quat_wxyz=q), st.mapper)
            return StepOutput(out.mode_step, sp, out.transitions)
        st.step = step
    else:
        st.rate_ff = mode
    nz = noise or MeasurementNoise()
    meas = lambda: add_noise(cargo_state_from_plant(b.plant.state), nz, rng["noise"])
    out = run_loop(st, b.actuator, meas, control_dt_s=b.control_dt_s, max_time_s=b.max_time_s)
    s = compute_summary(out.rows, out.transitions, completed=out.completed, reason=out.reason,
                        wall_time_s=0, t_start_s=0.0, t_end_s=out.t_end_s, extra={},
                        controller=b.controller_name, mission_name=b.mission_name, seed=0)
    tr = s["track"]; return out.completed, out.reason[:50], round(tr.get("load_pos_err_rms_m") or -1, 4), round(tr.get("load_pos_err_max_m") or -1, 4), round(out.t_end_s, 1)

if __name__ == "__main__":
    for k in [float(x) for x in sys.argv[1].split(",")]:
        for mode in sys.argv[2].split(","):
            t = time.time()
            print(k, mode, run(k, mode), f"{time.time()-t:.0f}s", flush=True)
