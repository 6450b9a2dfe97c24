# expect: 5 phases.track.trajectory.params.radius_m
phases:
  track:
    trajectory: {type: circle, params: {
      radius_m: !!binary "AAAA"}}
