# expect: 4 sim.control_rate_hz
sim:
  dt_s: 0.001
  control_rate_hz: 300
