# expect: 4 phases.setup.target_enu_m[2]
phases:
  setup:
    target_enu_m: [0, 0, high]
