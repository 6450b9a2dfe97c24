# expect: 3 limits.tilt_max_deg
limits:
  tilt_max_deg: 120
