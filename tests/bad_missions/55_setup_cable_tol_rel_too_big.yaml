# expect: 4 phases.setup.cable_tol_rel
phases:
  setup:
    cable_tol_rel: 0.8
