# expect: 9 phases.track.trajectory.params.points_enu_m[1]
phases:
  track:
    trajectory:
      type: waypoints
      params:
        points_enu_m:
          - [1, 0, 1]
          - [2, 0]
