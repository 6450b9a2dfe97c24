# expect: 3 link.backend
link:
  backend: mavros
