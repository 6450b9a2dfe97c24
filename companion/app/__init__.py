"""The asyncio shell of `companion fly`: `offboard` (the OffboardApp: tasks, entry point) owns one
`app_state.AppState` and passes it explicitly to its parts (no mixins): `control_loop` (the
mission step on telemetry), `flight_sequence` (the sequence task), `exit_paths` (Hold/Land
confirmed), `flight_stats`; beside them `link_setup` (telemetry rates, parameters), `options`
(exit codes, options, result), `failsafe` (stale telemetry), `run` (`run_fly`: bundled
simulator, backend, logs); the pure pre-flight checks are `companion.flight.preflight`.
May import everything below it; only the CLI prints (progress goes to a callback)."""
