"""sitl_sim: a bundled PX4 stand-in.

plant/ is the pure core (vehicle params, UAV + cable + load + ground physics, the PX4-like inner
loop, disturbances, faults, scenarios), written from Newton's laws independently of
companion.model.cargo; px4/ is PX4's vehicle logic (commander, position controller, battery);
wire/ is the MAVLink side (setpoint decoding, PARAM table, telemetry encoders); shell/ holds the
server's parts by job (intake, outbox, STATUSTEXT, dispatch, PARAM protocol, telemetry schedule,
vehicle control); clock.py paces the ticks and commands.py answers COMMAND_LONG/INT; server.py
wires them all under an asyncio clock; cli.py is the `sitl-sim` command. docs/sitl.md has the
table.
"""

__version__ = "0.1.0"
