# expect: 3 link.real_hardware
link:
  real_hardware: !!python/name:os.system
