# expect: 4 phases.pull.timeout_s
phases:
  pull:
    timeout_s: 0
