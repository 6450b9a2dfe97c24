# expect: 4 vehicle.m_l_kg
vehicle:
  file: ../../config/vehicles/paper_table1.yaml
  m_l_kg: -0.05
