"""URL grammar and the transports: one round-trip suite over every implementation."""

from __future__ import annotations

import asyncio
import os

import pytest

from companion.link.transport import (
    SerialTransport,
    TcpInTransport,
    TransportClosed,
    TransportError,
    memory_pair,
    open_fd_transport,
    open_transport,
)
from companion.link.url import DEFAULT_BAUD, LinkUrl, UrlError, parse_url


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udpout://127.0.0.1:14540", LinkUrl("udpout", "127.0.0.1", 14540)),
        ("udpin://0.0.0.0:14550", LinkUrl("udpin", "0.0.0.0", 14550)),
        ("udpin://127.0.0.1:0", LinkUrl("udpin", "127.0.0.1", 0)),
        ("tcpin://localhost:5760", LinkUrl("tcpin", "localhost", 5760)),
        ("serial:///dev/ttyUSB0:921600", LinkUrl("serial", path="/dev/ttyUSB0", baud=921600)),
        ("serial:///dev/pts/7", LinkUrl("serial", path="/dev/pts/7", baud=DEFAULT_BAUD)),
        ("UDPOUT://127.0.0.1:1", LinkUrl("udpout", "127.0.0.1", 1)),
    ],
)
def test_parse_good(url: str, expected: LinkUrl) -> None:
    got = parse_url(url)
    assert got == expected
    assert parse_url(str(got)) == got


@pytest.mark.parametrize(
    ("url", "fragment"),
    [
        ("", "empty"),
        ("127.0.0.1:14540", "missing '://'"),
        ("udp://127.0.0.1:14540", "unknown scheme"),
        ("udpin://:14540", "missing HOST"),
        ("udpout://127.0.0.1", "missing ':PORT'"),
        ("udpout://127.0.0.1:abc", "PORT 'abc'"),
        ("udpout://127.0.0.1:70000", "out of range"),
        ("udpout://127.0.0.1:0", "PORT 0"),
        ("udpout://127.0.0.1:-5", "PORT '-5'"),
        ("serial://dev/ttyS0:57600", "absolute"),
        ("serial:///dev/ttyS0:fast", "BAUD 'fast'"),
        ("serial:///dev/ttyS0:0", "must be positive"),
        ("udpin://127.0.0.1:14540?x=1", "unexpected characters"),
    ],
)
def test_parse_bad_is_one_line(url: str, fragment: str) -> None:
    with pytest.raises(UrlError) as err:
        parse_url(url)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"URL {url!r}: ")
    assert fragment in msg


async def _exchange(a, b, n: int = 50) -> None:
    """a talks first (b may be a listener that learns a's address), then both ways."""
    payloads = [os.urandom(1 + (i * 37) % 280) for i in range(n)]
    for p in payloads:
        await a.send(p)
    got = bytearray()
    want = b"".join(payloads)
    async with asyncio.timeout(5):
        while len(got) < len(want):
            got += await b.recv()
    assert bytes(got) == want
    for p in payloads:
        await b.send(p[::-1])
    back = bytearray()
    want_back = b"".join(p[::-1] for p in payloads)
    async with asyncio.timeout(5):
        while len(back) < len(want_back):
            back += await a.recv()
    assert bytes(back) == want_back


def test_memory_pair_roundtrip_and_close(run_async) -> None:
    async def main() -> None:
        a, b = memory_pair()
        async with a, b:
            await _exchange(a, b)
            a.close()
            with pytest.raises(TransportClosed):
                await b.recv()

    run_async(main(), 10)


def test_memory_pair_datagram_boundaries(run_async) -> None:
    async def main() -> None:
        a, b = memory_pair()
        await a.send(b"one")
        await a.send(b"two")
        assert await b.recv() == b"one"
        assert await b.recv() == b"two"
        assert b.recv_nowait() is None

    run_async(main(), 10)


def test_udp_in_out_roundtrip(run_async) -> None:
    async def main() -> None:
        server = await open_transport("udpin://127.0.0.1:0")
        host, port = server.local_address
        assert host == "127.0.0.1" and port > 0
        await server.send(b"nobody yet")  # no peer known yet: dropped, not an error
        assert server.dropped_tx == 1
        client = await open_transport(f"udpout://127.0.0.1:{port}")
        async with server, client:
            await _exchange(client, server)
            # datagram boundaries are kept
            await client.send(b"x" * 300)
            async with asyncio.timeout(5):
                assert await server.recv() == b"x" * 300

    run_async(main(), 20)


def test_udpin_answers_the_last_sender(run_async) -> None:
    async def main() -> None:
        server = await open_transport("udpin://127.0.0.1:0")
        port = server.local_address[1]
        c1 = await open_transport(f"udpout://127.0.0.1:{port}")
        c2 = await open_transport(f"udpout://127.0.0.1:{port}")
        async with server, c1, c2:
            await c1.send(b"from1")
            async with asyncio.timeout(5):
                assert await server.recv() == b"from1"
            await c2.send(b"from2")
            async with asyncio.timeout(5):
                assert await server.recv() == b"from2"
            await server.send(b"reply")
            async with asyncio.timeout(5):
                assert await c2.recv() == b"reply"
            assert c1.recv_nowait() is None

    run_async(main(), 20)


def test_udpin_locked_talks_to_its_peer_only(run_async) -> None:
    """lock_peer: nothing is sent before `lock`; afterwards only the peer is answered and
    only it (and allowed sources) is heard; the others are counted."""

    async def main() -> None:
        server = await open_transport("udpin://127.0.0.1:0", lock_peer=True)
        port = server.local_address[1]
        c1 = await open_transport(f"udpout://127.0.0.1:{port}")
        c2 = await open_transport(f"udpout://127.0.0.1:{port}")
        c3 = await open_transport(f"udpout://127.0.0.1:{port}")
        async with server, c1, c2, c3:
            await c1.send(b"hello")
            async with asyncio.timeout(5):
                data, addr = await server.recv_datagram()
            assert data == b"hello" and addr == c1.local_address
            await server.send(b"not yet")  # no peer until lock(): dropped, counted
            assert server.dropped_tx == 1
            server.lock(addr)
            server.allow_source(*c3.local_address)
            await c2.send(b"foreign")
            await c3.send(b"bridge")
            await c1.send(b"peer")
            async with asyncio.timeout(5):
                got = {await server.recv(), await server.recv()}
            assert got == {b"bridge", b"peer"}
            assert server.rejected_foreign == 1 and server.foreign_sources == {c2.local_address}
            await server.send(b"reply")
            async with asyncio.timeout(5):
                assert await c1.recv() == b"reply"
            assert c2.recv_nowait() is None and c3.recv_nowait() is None
            assert server.datagram and not SerialTransport.datagram and not TcpInTransport.datagram

    run_async(main(), 20)


def test_serial_over_pty(run_async, pty_pair) -> None:
    master, slave_path = pty_pair

    async def main() -> None:
        dev = await open_transport(f"serial://{slave_path}:115200")
        peer = await open_fd_transport(master)
        async with dev, peer:
            await _exchange(peer, dev, n=200)

    run_async(main(), 20)


def test_tcpin_roundtrip(run_async) -> None:
    async def main() -> None:
        server = await open_transport("tcpin://127.0.0.1:0")
        port = server.local_address[1]
        async with server:
            reader, writer = await asyncio.open_connection("127.0.0.1", port)
            writer.write(b"hello tcp")
            await writer.drain()
            got = b""
            async with asyncio.timeout(5):
                while len(got) < 9:
                    got += await server.recv()
            assert got == b"hello tcp"
            await server.send(b"answer")
            async with asyncio.timeout(5):
                assert await reader.readexactly(6) == b"answer"
            writer.close()

    run_async(main(), 20)


def test_open_errors_are_one_line(run_async, tmp_path) -> None:
    async def main() -> None:
        with pytest.raises(TransportError) as err:
            await open_transport(f"serial://{tmp_path}/nope:57600")
        assert "\n" not in str(err.value) and "nope" in str(err.value)
        with pytest.raises(UrlError):
            await open_transport("bogus://x")

    run_async(main(), 10)


def test_rx_queue_is_bounded(run_async) -> None:
    async def main() -> None:
        a, b = memory_pair()
        b._rx_max = 100
        for i in range(250):
            await a.send(bytes([i % 256]))
        assert b.dropped_rx == 150
        assert await b.recv() == bytes([150])

    run_async(main(), 10)


@pytest.mark.parametrize("kind", ["memory", "udp"])
def test_recv_until_returns_data_none_at_the_deadline_and_raises_when_closed(run_async, kind: str) -> None:
    async def main() -> None:
        if kind == "memory":
            a, b = memory_pair()
        else:
            b = await open_transport("udpin://127.0.0.1:0")
            a = await open_transport(f"udpout://127.0.0.1:{b.local_address[1]}")
        loop = asyncio.get_running_loop()
        # nothing sent: None once the deadline has passed, not before
        t0 = loop.time()
        assert await b.recv_until(t0 + 0.05) is None
        assert loop.time() >= t0 + 0.05 - 1e-3
        assert await b.recv_until(loop.time() - 1.0) is None  # a past deadline does not wait
        # queued data is returned at once, even with a past deadline
        arrived = asyncio.Event()
        deliver = b.deliver

        def deliver_and_signal(data: bytes, addr: object = None) -> None:
            deliver(data, addr)
            arrived.set()

        b.deliver = deliver_and_signal  # type: ignore[method-assign]
        a.send_nowait(b"one")
        async with asyncio.timeout(5):  # the datagram reaching the queue: an event, not a poll
            await arrived.wait()
        assert await b.recv_until(loop.time() - 1.0) == b"one"
        # data arriving while waiting wakes the waiter before its deadline (sent once the
        # waiter is parked; the deadline is far enough that no stall of the machine reaches it)
        loop.call_soon(a.send_nowait, b"two")
        deadline = loop.time() + 10.0
        assert await b.recv_until(deadline) == b"two"
        assert loop.time() < deadline
        # closing wakes a waiter with TransportClosed, before its deadline
        loop.call_soon(b.close)
        deadline = loop.time() + 10.0
        with pytest.raises(TransportClosed):
            await b.recv_until(deadline)
        assert loop.time() < deadline
        a.close()

    run_async(main(), 30)
