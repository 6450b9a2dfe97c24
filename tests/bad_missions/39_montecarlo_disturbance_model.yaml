# expect: 4 montecarlo.disturbance.model
montecarlo:
  disturbance:
    model: gusty
