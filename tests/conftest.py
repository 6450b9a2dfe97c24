"""Shared fixtures for loopback tests (generic: any engineer may use them).

- `pty_pair`: a pseudo-terminal pair ``(master_fd, slave_path)``; open the slave with
  ``open_transport(f"serial://{slave_path}:57600")`` and wrap the master with
  ``open_fd_transport(master_fd)``. Both fds are closed after the test.
- `run_async`: run a coroutine to completion under a wall-clock bound (no pytest-asyncio here).
- `sitl_config`: a `sitl_sim.server.SitlConfig` listening on an ephemeral 127.0.0.1 UDP port
  (``udpin://127.0.0.1:0``), seeded, real-time x1; override fields with `dataclasses.replace`.
  Start it with ``async with SitlServer(cfg) as sim:`` and read ``sim.local_address``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Callable, Coroutine, Iterator
from typing import Any

import pytest


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    try:
        yield master, path
    finally:
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def run_async() -> Callable[..., Any]:
    def run(coro: Coroutine[Any, Any, Any], timeout_s: float = 60.0) -> Any:
        async def bounded() -> Any:
            async with asyncio.timeout(timeout_s):
                return await coro

        return asyncio.run(bounded())

    return run


@pytest.fixture
def sitl_config() -> Any:
    from sitl_sim.server import SitlConfig

    return SitlConfig(connect="udpin://127.0.0.1:0", seed=1)
