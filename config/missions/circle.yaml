# Lift, then carry the load once around a 1 m circle at 1 m height (peak 0.79 m/s).
name: circle
vehicle: ../vehicles/paper_table1.yaml

controller:
  type: dq

phases:
  raise: {profile: cosine, height_m: 1.0, duration_s: 3.0}
  track:
    trajectory:
      type: circle
      params: {radius_m: 1.0, period_s: 8.0, turns: 1, ramp_s: 2.0, yaw_mode: fixed}
  hold: {duration_s: 2.0}

sim:
  duration_max_s: 40.0
