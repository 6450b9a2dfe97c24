# expect: 5 phases.setup.pos_tol_max_m
phases:
  setup:
    pos_tol_m: 0.05
    pos_tol_max_m: 0.04
