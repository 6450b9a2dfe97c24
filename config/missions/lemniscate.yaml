# Lift, then carry the load twice around a figure eight (lemniscate of Gerono, 3 m × 1.5 m) at
# 1.2 m, heading along the path.
name: lemniscate
vehicle: ../vehicles/paper_table1.yaml

controller:
  type: dq

phases:
  raise: {profile: cosine, height_m: 1.2, duration_s: 3.0}
  track:
    trajectory:
      type: lemniscate
      params: {half_width_m: 1.5, period_s: 12.0, turns: 2, ramp_s: 3.0, yaw_mode: tangent}
  hold: {duration_s: 2.0}

sim:
  duration_max_s: 60.0
