# expect: 4 name
name: a
sim: {dt_s: 0.001}
name: b
