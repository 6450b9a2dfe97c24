# expect: 4 vehicle.mass_kg
vehicle:
  file: ../../config/vehicles/paper_table1.yaml
  mass_kg: 1.0
