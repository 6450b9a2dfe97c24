# expect: 5 phases.track.trajectory.type
phases:
  track:
    trajectory:
      type: spiral
