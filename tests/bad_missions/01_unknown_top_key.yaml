# expect: 3 controler
name: x
controler: {type: dq}
