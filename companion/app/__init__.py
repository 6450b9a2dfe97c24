"""The asyncio shell of `companion fly`: `offboard` (the OffboardApp: tasks, flight sequence,
the mission step on telemetry), `options` (exit codes, options, result), `preflight` (pure
pre-flight checks), `failsafe` (stale telemetry), `run` (`run_fly`: bundled simulator, backend,
logs). May import everything below it; only the CLI prints (progress goes to a callback)."""
