# expect: 4 scenario.uav_pos_enu_m
scenario:
  load_pos_enu_m: [50.0, 0.0, 0.0]
  uav_pos_enu_m: [50.1, 0.0, 0.0]
