# expect: 2 name
name: 42
