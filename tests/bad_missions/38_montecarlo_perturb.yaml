# expect: 3 montecarlo.perturb[1]
montecarlo:
  perturb: [m_v, mass]
