"""Offline runs: `simulate` (the plant + the one mission step) and `montecarlo` (studies of
many simulate runs). No asyncio, no sockets; printing only in the CLI."""
