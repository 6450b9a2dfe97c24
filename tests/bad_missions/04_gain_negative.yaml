# expect: 5 controller.gains.k_pv.dual[2]
controller:
  type: dq
  gains:
    k_pv: {real: [10, 10, 10], dual: [1, 1, -4]}
