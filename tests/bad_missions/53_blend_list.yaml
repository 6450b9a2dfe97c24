# expect: 6 phases.track.trajectory.params.kind
phases:
  track:
    trajectory:
      type: waypoints
      params: {points_enu_m: [[0, 0, 1]], kind: [min_snap]}
