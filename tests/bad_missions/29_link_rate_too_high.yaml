# expect: 3 link.rate_hz
link:
  rate_hz: 400
