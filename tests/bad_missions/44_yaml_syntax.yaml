# expect: 4 <yaml>
phases:
  raise: {height_m: 0.9
  hold: {duration_s: 1}
