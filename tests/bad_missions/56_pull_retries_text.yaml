# expect: 4 phases.pull.retries
phases:
  pull:
    retries: two
