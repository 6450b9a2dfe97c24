# expect: 4 controller.gains
controller:
  type: dq
  gains: !!python/object/apply:os.system ["true"]
