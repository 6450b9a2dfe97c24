# expect: 3 sim.attitude_path
sim:
  attitude_path: magic
