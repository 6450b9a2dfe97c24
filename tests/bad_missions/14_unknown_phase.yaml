# expect: 3 phases.lift
phases:
  lift: {height_m: 1}
