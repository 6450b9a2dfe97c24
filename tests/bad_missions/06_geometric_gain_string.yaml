# expect: 4 controller.geometric.k_x
controller:
  geometric:
    k_x: fast
