"""Shared fixtures for loopback tests (generic: any engineer may use them).

- `pty_pair`: a pseudo-terminal pair ``(master_fd, slave_path)``; open the slave with
  ``open_transport(f"serial://{slave_path}:57600")`` and wrap the master with
  ``open_fd_transport(master_fd)``. Both fds are closed after the test.
- `run_async`: run a coroutine to completion under a wall-clock bound (no pytest-asyncio here).
- `sitl_config`: a `sitl_sim.server.SitlConfig` listening on an ephemeral 127.0.0.1 UDP port
  (``udpin://127.0.0.1:0``), seeded, real-time x1; override fields with `dataclasses.replace`.
  Start it with ``async with SitlServer(cfg) as sim:`` and read ``sim.local_address``.
- `_no_leaks` (autouse): fails a test that leaves behind an open socket (and so a bound port),
  a child process (running or an unreaped zombie) or an unfinished asyncio task. It compares
  cheap snapshots of /proc taken around the test, after its function-scoped fixtures are torn
  down; resources of module- or session-scoped fixtures exist before the first snapshot.

Hypothesis runs every property test of the suite under one profile, loaded here before any test
module is imported (a profile loaded by one test module would leak into the others): 150
examples and no deadline, since a test never judges wall-clock speed (that is `benchmarks/`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any

import pytest
from helpers import SIM1
from hypothesis import settings

settings.register_profile("cargo-dq", max_examples=150, deadline=None)
settings.load_profile("cargo-dq")

# --- leak check --------------------------------------------------------------------------------


def _open_sockets() -> dict[str, int]:
    """{'socket:[inode]': fd} of this process's open sockets (from /proc/self/fd)."""
    found: dict[str, int] = {}
    for name in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{name}")
        except OSError:  # the fd of the listing itself, or one closed meanwhile
            continue
        if target.startswith("socket:"):
            found[target] = int(name)
    return found


def _children() -> set[int]:
    """Pids whose parent is this process (running or zombie), from /proc/<pid>/stat."""
    try:  # cheap common case: no child at all (WNOWAIT: look, do not reap)
        os.waitid(os.P_ALL, 0, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    except ChildProcessError:
        return set()
    me = os.getpid()
    kids: set[int] = set()
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and ')' so split at the last ')'
        if int(stat.rsplit(b")", 1)[1].split()[1]) == me:
            kids.add(int(name))
    return kids


def _live_tasks() -> set[asyncio.Task[Any]]:
    """Every asyncio task of any loop in this process that has not finished."""
    # asyncio keeps a weak registry of all tasks (all_tasks() only sees one running loop); 3.12
    # split it into scheduled and eager tasks
    tasks = asyncio.tasks
    registry = getattr(tasks, "_all_tasks", None)
    if registry is None:
        registry = [*tasks._scheduled_tasks, *tasks._eager_tasks]
    return {t for t in list(registry) if not t.done()}


def _describe_sockets(inodes: dict[str, int]) -> list[str]:
    """'fd 12 udp 127.0.0.1:40123' lines for leaked sockets, with the bound address if inet."""
    by_inode: dict[str, str] = {}
    for proto in ("tcp", "udp", "tcp6", "udp6"):
        with contextlib.suppress(OSError), open(f"/proc/net/{proto}") as f:
            for row in f.readlines()[1:]:
                cols = row.split()
                addr_hex, port_hex = cols[1].rsplit(":", 1)
                if len(addr_hex) == 8:
                    addr = ".".join(str(b) for b in reversed(bytes.fromhex(addr_hex)))
                else:
                    addr = f"[{addr_hex}]"
                by_inode[cols[9]] = f"{proto} {addr}:{int(port_hex, 16)}"
    out = []
    for target, fd in sorted(inodes.items(), key=lambda kv: kv[1]):
        inode = target[len("socket:[") : -1]
        out.append(f"fd {fd} {by_inode.get(inode, target)}")
    return out


def _describe_child(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        cmd = ""
    return f"pid {pid} {cmd or '(zombie: exited, never waited for)'}"


def _is_resource_tracker(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"multiprocessing.resource_tracker" in f.read()
    except OSError:
        return False


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    sockets_before = _open_sockets()
    children_before = _children()
    tasks_before = _live_tasks()
    yield
    problems: list[str] = []
    new_sockets = {k: v for k, v in _open_sockets().items() if k not in sockets_before}
    if new_sockets:
        problems.append("open sockets: " + "; ".join(_describe_sockets(new_sockets)))
    # multiprocessing's resource tracker is one helper per interpreter, started by the first pool
    # or Dask cluster and kept for the interpreter's life by design: not a leak
    new_children = {p for p in _children() - children_before if not _is_resource_tracker(p)}
    if new_children:
        problems.append("child processes: " + "; ".join(_describe_child(p) for p in sorted(new_children)))
    new_tasks = _live_tasks() - tasks_before
    if new_tasks:
        problems.append("asyncio tasks not finished: " + "; ".join(sorted(t.get_name() for t in new_tasks)))
    if problems:
        pytest.fail("test leaked " + " | ".join(problems), pytrace=False)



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


class MavClient:
    """A minimal pymavlink client over any `companion.link.transport` end (tests only).

    Use as ``async with MavClient(transport) as c:``; a reader task parses everything that
    arrives into ``c.messages`` (in order) and ``c.latest[(type, compid)]``. ``await
    c.wait(pred, timeout_s)`` waits for the first new message satisfying ``pred``.
    Sends a GCS HEARTBEAT (type 6) on entry.
    """

    def __init__(self, transport: Any, sysid: int = 255, compid: int = 190) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.mavlink = mavlink
        self.t = transport
        self._out: list[bytes] = []
        sink = type("Sink", (), {"write": lambda _s, b: self._out.append(bytes(b))})()
        self.mav = mavlink.MAVLink(sink, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list[Any] = []
        self.latest: dict[tuple[str, int], Any] = {}
        self._event = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> MavClient:
        self._task = asyncio.create_task(self._reader(), name="mavclient reader")
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 0))
        await self.flush()
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        self.t.close()

    async def _reader(self) -> None:
        from companion.link.transport import TransportClosed

        try:
            while True:
                data = await self.t.recv()
                for m in self.parser.parse_buffer(data) or []:
                    if m.get_type() == "BAD_DATA":
                        continue
                    self.messages.append(m)
                    self.latest[(m.get_type(), m.get_srcComponent())] = m
                self._event.set()
        except TransportClosed:
            pass

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    async def flush(self) -> None:
        out, self._out = self._out, []
        for b in out:
            await self.t.send(b)

    async def wait(self, pred: Callable[[Any], bool], timeout_s: float, start: int | None = None) -> Any:
        """First message from index `start` (default: now) for which pred(msg) is true."""
        i = len(self.messages) if start is None else start
        async with asyncio.timeout(timeout_s):
            while True:
                while i < len(self.messages):
                    m = self.messages[i]
                    i += 1
                    if pred(m):
                        return m
                self._event.clear()
                await self._event.wait()

    async def command(
        self, command: int, *params: float, target_component: int = 1, timeout_s: float = 5.0
    ) -> Any:
        """COMMAND_LONG with NaN for unused params (as MAVSDK does); returns the first COMMAND_ACK."""
        p = [float(v) for v in params] + [float("nan")] * (7 - len(params))
        start = len(self.messages)
        self.send(self.mav.command_long_encode(1, target_component, command, 0, *p))
        await self.flush()
        return await self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, start
        )

    def attitude_target(
        self,
        time_boot_ms: int,
        q_ned_frd: tuple[float, ...],
        thrust: float,
        type_mask: int = 7,
        rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.send(
            self.mav.set_attitude_target_encode(
                time_boot_ms, 1, 1, type_mask, list(q_ned_frd), *rates_frd, thrust
            )
        )


@pytest.fixture
def mav_client() -> type[MavClient]:
    return MavClient


@pytest.fixture(scope="session")
def sim1_path() -> Path:
    """The paper_sim1 mission file (every command's default mission)."""
    return SIM1


@pytest.fixture(scope="session")
def sim1(sim1_path: Path) -> Any:
    """The typed paper_sim1 mission, loaded once (a frozen `Mission`: tests share it)."""
    from companion.mission.load import load_mission

    return load_mission(sim1_path)
