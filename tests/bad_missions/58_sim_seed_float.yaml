# expect: 3 sim.seed
sim:
  seed: 1.5
