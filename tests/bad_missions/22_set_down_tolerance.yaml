# expect: 5 phases.set_down.cable_tol_m
phases:
  lower: {}
  set_down:
    cable_tol_m: 0.2
    slack_m: 0.1
