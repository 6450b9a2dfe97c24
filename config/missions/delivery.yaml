# A full delivery: lift the load off the ground, carry it through waypoints, lower it, set it
# down (the cable goes slack), release it, and land beside it.
name: delivery
vehicle: ../vehicles/paper_table1.yaml

controller:
  type: dq

scenario:
  load_pos_enu_m: [0.0, 0.0, 0.0]
  uav_pos_enu_m: [0.15, 0.0, 0.0]

phases:
  setup: {duration_s: 2.5}
  raise: {profile: cosine, height_m: 1.0, duration_s: 3.0}
  track:
    trajectory:
      type: waypoints
      params:
        points_enu_m: [[1.5, 0.0, 1.2], [1.5, 1.5, 1.2], [3.0, 1.5, 1.0]]
        kind: min_snap
        speed_m_s: 0.8
        dwell_s: 0.5
  hold: {duration_s: 1.5}
  lower: {height_m: 0.05, speed_m_s: 0.3}
  set_down: {speed_m_s: 0.1, slack_m: 0.1}
  release: {duration_s: 1.0}
  land: {offset_enu_m: [0.3, 0.0, 0.0], speed_m_s: 0.3}

limits:
  geofence: {min_enu_m: [-2.0, -2.0, -0.5], max_enu_m: [5.0, 4.0, 3.0]}

sim:
  duration_max_s: 60.0
