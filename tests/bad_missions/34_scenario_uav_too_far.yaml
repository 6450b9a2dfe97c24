# expect: 3 scenario.uav_pos_enu_m
scenario:
  uav_pos_enu_m: [1.0, 0.0, 0.0]
  load_pos_enu_m: [0.0, 0.0, 0.0]
