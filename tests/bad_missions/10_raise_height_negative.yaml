# expect: 4 phases.raise.height_m
phases:
  raise:
    height_m: -0.9
