# expect: 5 limits.geofence
limits:
  geofence:
    min_enu_m: [-5, -5, 0]
    max_enu_m: [5, -6, 5]
