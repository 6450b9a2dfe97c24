# expect: 6 phases.track.trajectory.params.points_enu_m
phases:
  track:
    trajectory:
      type: waypoints
      params: {speed_m_s: 1.0}
