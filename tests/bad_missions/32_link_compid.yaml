# expect: 3 link.load_compid
link:
  load_compid: 300
