"""PX4's vehicle logic as the simulator imitates it, without I/O: the commander (arming, flight
modes, failsafes, offboard loss), PX4's custom_mode encoding, the multicopter position
controller used in Hold/Land/Takeoff, and the battery model.

Must not import asyncio, socket, pymavlink or `companion` (but `companion.algebra` and
`companion.errors`); it may use `sitl_sim.plant`. The MAVLink side (HEARTBEAT, COMMAND_ACK, ...) is in
`sitl_sim.wire`.
"""
