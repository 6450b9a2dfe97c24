# expect: 4 phases.setup.noise_k
phases:
  setup:
    noise_k: -1
