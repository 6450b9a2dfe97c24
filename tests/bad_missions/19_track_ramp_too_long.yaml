# expect: 6 phases.track.trajectory.params.ramp_s
phases:
  track:
    trajectory:
      type: circle
      params: {period_s: 4.0, turns: 1, ramp_s: 5.0}
