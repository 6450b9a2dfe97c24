"""The asyncio shell of `companion fly`: `offboard` (the OffboardApp: tasks, entry point) with its
parts `app_state`, `control_loop` (the mission step on telemetry), `flight_sequence`,
`exit_paths` (Hold/Land confirmed), `flight_stats`, `link_setup` (telemetry rates, parameters),
`options` (exit codes, options, result), `companion.flight.preflight` (pure pre-flight checks), `failsafe`
(stale telemetry), `run` (`run_fly`: bundled simulator, backend, logs).
May import everything below it; only the CLI prints (progress goes to a callback)."""
