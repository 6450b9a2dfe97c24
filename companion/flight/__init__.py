"""Flight logic, pure core: the reference trajectories (`trajectories/`), the mode machine
(`modes`, its parts by job in `mode_*`) with its guards (`guards`) and flight envelope
(`limits`), and the one mission step (`step`) that joins the mode machine, the controllers and
the MAVLink boundary for `fly` and `simulate` alike. Must not import asyncio, sockets,
pymavlink, the app or the link transports; no printing, no clock of its own (time is
`CargoState.t_s`)."""
