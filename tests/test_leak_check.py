"""The leak check of tests/conftest.py sees what it must: sockets with their port, children, tasks."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys

from conftest import _children, _describe_sockets, _live_tasks, _open_sockets


def test_an_open_socket_is_seen_with_its_bound_port():
    before = _open_sockets()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        new = {k: v for k, v in _open_sockets().items() if k not in before}
        assert list(new.values()) == [s.fileno()]
        assert _describe_sockets(new) == [f"fd {s.fileno()} udp 127.0.0.1:{port}"]
    finally:
        s.close()
    assert _open_sockets() == before


def test_a_child_is_seen_until_it_is_waited_for():
    before = _children()
    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        assert _children() - before == {proc.pid}
        proc.stdin.close()  # type: ignore[union-attr]
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.pid not in _children()


def test_an_unfinished_task_of_an_open_loop_is_seen():
    loop = asyncio.new_event_loop()
    try:
        task = loop.create_task(asyncio.sleep(3600), name="sleeper")
        assert task in _live_tasks()
        task.cancel()
        loop.run_until_complete(asyncio.gather(task, return_exceptions=True))
        assert task not in _live_tasks()
    finally:
        loop.close()
