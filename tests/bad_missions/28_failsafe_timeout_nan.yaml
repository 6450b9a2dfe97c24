# expect: 3 failsafes.telemetry_timeout_s
failsafes:
  telemetry_timeout_s: .nan
