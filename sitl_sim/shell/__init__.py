"""The simulator's shell parts, one job each, composed by `sitl_sim.server.SitlServer`.

- `shared`: what the parts share: the simulated time they read (`SimTime`) and the link counters.
- `intake`: incoming bytes → parsed messages: drain the transport, parse, check signatures, hold
  messages for the rx latency fault, queue them for handling.
- `outbox`: outgoing packets → datagrams: tx loss and latency, coalescing, flushing; signing of
  what goes out.
- `statustext`: STATUSTEXT (chunked as PX4 does) and the once-a-second warnings of refusals.
- `dispatch`: one handled message → the part that answers it (setpoints, commands, PARAM
  protocol, TIMESYNC, PING).
- `param_protocol`: the parameter set the stand-in exposes and the PARAM protocol's handlers.
- `telemetry_schedule`: which telemetry is due when (SET_MESSAGE_INTERVAL), the lockstep burst,
  the encoders by message id, the load's ODOMETRY with its latency and noise.
- `vehicle_control`: what the vehicle flies each tick: the offboard setpoint or the autopilot's
  own Hold/Land/Takeoff, mode entry, the landed state.

Each part is a small class over its own state; what it needs from the others comes in as
constructor arguments (collaborators or callables), never by inheritance. No asyncio (the clock
and the server own the event loop); may import pymavlink, `sitl_sim.{config,commands,plant,px4,
wire}` and `companion.link.{signing,transport}`; must not import `sitl_sim.server` (the server
imports them). Logging only; never prints.
"""
