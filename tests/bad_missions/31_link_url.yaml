# expect: 3 link.connect
link:
  connect: localhost:14540
