# expect: 4 phases.track.trajectory.type
phases:
  track:
    trajectory:
      params: {radius_m: 1.0}
