# expect: 5 controller.gains.k_vv.real
controller:
  type: dq
  gains:
    k_vv: {real: [1, 1], dual: [1, 1, 4]}
