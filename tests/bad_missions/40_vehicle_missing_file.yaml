# expect: 2 vehicle
vehicle: ../vehicles/nope.yaml
