# expect: 2 limits
limits: 30
