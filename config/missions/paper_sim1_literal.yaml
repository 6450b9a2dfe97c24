# Simulation 1 of the paper (Yuan & Ryll), Table I read literally (see ../../../shared/paper/NOTES.md
# points 4 and 6): the paper's gains, its 0.01 s time step, the literal raise velocity
# ż = 0.5 sin(πt/3) for 3 s (which climbs 3/π ≈ 0.955 m, past H = 0.9 m), the Setup target
# given as a step, and the paper's own torque-level attitude law. These gains may not hold up:
# the point of this file is to report honestly what happens.
name: paper_sim1_literal
vehicle: ../vehicles/paper_table1.yaml

controller:
  type: dq
  gains:                      # Table I: real part (attitude / cable direction) + dual part ε (position)
    k_pv: {real: [10, 10, 10], dual: [1, 1, 4]}
    k_vv: {real: [1, 1, 1], dual: [1, 1, 4]}
    k_pl: {real: [2, 2, 2], dual: [1, 1, 4]}
    k_vl: {real: [0.5, 0.5, 0.5], dual: [1, 1, 4]}
  # geometric gains: matched to these by companion.control.gains.match_geometric_gains

scenario:                     # Table I: load at the origin on the ground, UAV on the ground at (l/2, 0, 0)
  load_pos_enu_m: [0.0, 0.0, 0.0]
  uav_pos_enu_m: [0.15, 0.0, 0.0]
  uav_yaw_deg: 0.0

phases:
  setup:
    target_enu_m: [0.0, 0.0, 0.3]   # right above the load, cable just straight
    profile: step
    timeout_s: 20.0
  pull:
    timeout_s: 3.0
  raise:
    profile: literal
    v_peak_m_s: 0.5
    duration_s: 3.0
  track:
    trajectory: {type: paper_table1, params: {duration_s: 6.0, v_peak_m_s: [1.0, 0.5, 0.5]}}
  hold:
    duration_s: 2.0

sim:
  dt_s: 0.001                 # physics step
  control_rate_hz: 100        # the paper's 0.01 s time step
  attitude_path: torque       # the paper's own attitude law (eq:drone controller) on the rigid body
  duration_max_s: 40.0
