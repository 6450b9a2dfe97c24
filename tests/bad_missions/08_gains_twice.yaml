# expect: 4 controller.gains
controller:
  type: dq
  gains: {}
  dq: {}
