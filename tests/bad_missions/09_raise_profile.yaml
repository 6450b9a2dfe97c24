# expect: 4 phases.raise.profile
phases:
  raise:
    profile: sine
