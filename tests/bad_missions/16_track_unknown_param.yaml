# expect: 6 phases.track.trajectory.params.radius
phases:
  track:
    trajectory:
      type: circle
      params: {radius: 2.0}
