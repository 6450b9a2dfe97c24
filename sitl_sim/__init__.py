"""sitl_sim: a bundled PX4 stand-in.

plant/ is the pure core (vehicle params, UAV + cable + load + ground physics, the PX4-like inner
loop, disturbances, faults, scenarios), written from Newton's laws independently of
companion.model.cargo; px4/ is PX4's vehicle logic (commander, position controller, battery);
wire/ is the MAVLink side (setpoint decoding, PARAM protocol, telemetry encoders); server.py
wires them under an asyncio clock, cli.py is the `sitl-sim` command. docs/sitl.md has the table.
"""

__version__ = "0.1.0"
