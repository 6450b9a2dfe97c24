# expect: 4 phases.hold.duration_s
phases:
  hold:
    duration_s: "2"
