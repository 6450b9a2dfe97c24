# expect: 3 controller.gains
controller:
  gains: [1, 2, 3]
