"""The simulator's pure physics: vehicle parameters, the UAV/cable/load/ground plant and its
numba kernels, a PX4-like inner loop (attitude → rates → mixer), disturbances, fault injection,
start scenarios and step-response helpers.

Plain types only (`sitl_sim.plant.types`: tuples of floats, numpy arrays); conversion to the
companion's state types happens in the shell. Must not import asyncio, socket, pymavlink, or
anything from `companion` except the dependency-free error root `companion.errors` (so the YAML
loaders' errors are `CargoDqError`s). No printing; the only I/O is reading YAML files.
`tests/test_sitl_layout.py` checks the imports.
"""
