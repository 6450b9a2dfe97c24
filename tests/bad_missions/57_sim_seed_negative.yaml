# expect: 3 sim.seed
sim:
  seed: -3
