# expect: 3 phases.land
phases:
  land: {speed_m_s: 0.3}
