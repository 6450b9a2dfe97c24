# paper_sim1.yaml with preview: the controller sees the planned reference 0.2 s ahead and behind
# (a 0.4 s window; docs/control.md §10), so the Table I profile's acceleration steps are flown
# without the transient an instant cable tilt costs. Otherwise identical to:
#
# Simulation 1 of the paper with the project's default gains: the same scenario as
# paper_sim1_literal.yaml, the faithful raise z = (H/2)(1 − cos(πt/3)) to H = 3l = 0.9 m at rest,
# a smooth Setup move, and attitude + thrust setpoints into the PX4-like inner loop, as in flight.
# This is the mission every command defaults to.
name: paper_sim1_preview
vehicle: ../vehicles/paper_table1.yaml

controller:
  type: dq
  preview: {horizon_s: 0.4}
  # no gains given: the project defaults, companion.control.gains.default_gains (pole placement
  # with time-scale separation, docs/control.md); the geometric baseline's are matched to them.

scenario:
  load_pos_enu_m: [0.0, 0.0, 0.0]
  uav_pos_enu_m: [0.15, 0.0, 0.0]
  uav_yaw_deg: 0.0

phases:
  setup:
    target_enu_m: [0.0, 0.0, 0.3]
    profile: min_snap
    duration_s: 2.5
    pos_tol_m: 0.03
    vel_tol_m_s: 0.05
    cable_tol_m: 0.02
    dwell_s: 0.2
    timeout_s: 15.0
  pull:
    thrust_ratio: 1.0
    timeout_s: 3.0
  raise:
    profile: cosine
    height_m: 0.9
    duration_s: 3.0
  track:
    trajectory: {type: paper_table1}
  hold:
    duration_s: 2.0

limits:
  tilt_max_deg: 45.0
  swing_max_deg: 45.0
  speed_max_m_s: 5.0
  geofence: {min_enu_m: [-5.0, -5.0, -0.5], max_enu_m: [10.0, 10.0, 6.0]}

failsafes:
  telemetry_timeout_s: 0.3
  load_timeout_s: 0.3
  action: hold
  on_interrupt: hold

link:
  backend: pymavlink
  rate_hz: 100

sim:
  dt_s: 0.001
  control_rate_hz: 100
  attitude_path: inner_loop
  duration_max_s: 40.0

montecarlo:
  snr_db: 35.0
  perturb: [m_v, m_l, cable_length, inertia]
  disturbance: {model: ou, force_sigma_n: 0.1, torque_sigma_nm: 0.002, tau_s: 0.5}
