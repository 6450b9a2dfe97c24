# expect: 3 failsafes.action
failsafes:
  action: panic
