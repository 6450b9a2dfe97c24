# expect: 4 phases.setup.target_enu_m
phases:
  setup:
    target_enu_m: [0, 0]
