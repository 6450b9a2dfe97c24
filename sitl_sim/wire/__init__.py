"""The simulator's MAVLink wire side: message ids and default rates, the fast packer, decoding
of offboard setpoints, the PARAM protocol's table and encodings, and the telemetry encoders.

Everything that crosses between ENU/FLU (inside) and NED/FRD (on the wire) is converted here,
through `companion.algebra.frames`. May import pymavlink, `sitl_sim.plant`, `sitl_sim.px4` and
`companion.algebra`; must not import asyncio or sockets (the server owns the clock and the
transport) nor `sitl_sim.server`.
"""
