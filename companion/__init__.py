"""cargo-dq companion: dual-quaternion control of a quadrotor carrying a cable-suspended load.

Pure core (no I/O): dq, frames, state, model, control, modes, trajectories, mission.
Shell: link (MAVLink transports and backends), app (asyncio offboard), commands (CLI).
"""

__version__ = "0.1.0"
