# expect: 3 controller.type
controller:
  type: pid
