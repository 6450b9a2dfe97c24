# expect: 5 controller.gains.k_pz
controller:
  type: dq
  gains:
    k_pz: {real: [1, 1, 1], dual: [1, 1, 1]}
