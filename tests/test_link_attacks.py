"""Attacks on the companion's link over loopback: the 2-byte flood, a foreign sender, and a
read-only extra source (motion-capture bridge). Every wait is a bounded wait on a condition."""

from __future__ import annotations

import socket

from _linkpeers import OFFBOARD, Peer, companion, peer, port_of, until

from companion.link.transport import LinkCounters, open_transport


def test_two_byte_flood_does_not_swallow_genuine_datagrams(run_async) -> None:
    """b'\\xfd\\xff' opens a 255-byte frame; a parser carrying it across datagrams eats the next
    genuine ones (measured on the old code: 1 of 200 heartbeats got through)."""

    async def main() -> None:
        async with companion() as be:
            port = port_of(be)
            async with peer(port, 1, 1) as vehicle, peer(port, 66, 1) as attacker:
                vehicle.heartbeat()
                assert await until(lambda: be.status is not None)
                n = 200
                for _ in range(n):
                    attacker.send_raw(b"\xfd\xff")
                    attacker.send_raw(b"\xfd\xff")
                    vehicle.heartbeat()
                hbs = lambda: sum(m.get_type() == "HEARTBEAT" for m in be.seen)  # noqa: E731
                assert await until(lambda: hbs() == n + 1)
                # the flood came from a foreign address: dropped before parsing, and counted
                assert be.link_counters().rejected_foreign == 2 * n

    run_async(main(), 30)


def test_flood_from_the_vehicles_own_address_is_cut_per_datagram(run_async) -> None:
    """Even from the locked peer's address (spoofed source), a partial frame dies with its datagram."""

    async def main() -> None:
        async with companion() as be, peer(port_of(be), 1, 1) as vehicle:
            vehicle.heartbeat()
            assert await until(lambda: be.status is not None)
            n = 100
            for _ in range(n):
                vehicle.send_raw(b"\xfd\xff")
                vehicle.heartbeat()
            hbs = lambda: sum(m.get_type() == "HEARTBEAT" for m in be.seen)  # noqa: E731
            assert await until(lambda: hbs() == n + 1)
            assert be.rx_bad >= n  # each cut-off partial frame counted

    run_async(main(), 30)


def test_foreign_sender_gets_nothing_and_is_not_believed(run_async) -> None:
    """Old code: udpin answered the last sender (10 of 10 companion heartbeats went to it)."""

    async def main() -> None:
        async with companion() as be:
            port = port_of(be)
            async with peer(port, 1, 1) as vehicle, peer(port, 1, 1) as attacker:
                # before the autopilot is found the companion sends nowhere, even to a talker
                attacker.send(attacker.mav.heartbeat_encode(6, 8, 0, 0, 4))  # a GCS, not sysid 1/1
                await be.send_heartbeat()
                vehicle.heartbeat()
                assert await until(lambda: be.status is not None)
                # the attacker impersonates the autopilot: armed in OFFBOARD, and ACKs commands
                for _ in range(20):
                    attacker.heartbeat(custom_mode=OFFBOARD, armed=True)
                    attacker.send(attacker.mav.command_ack_encode(400, 0))
                assert await until(lambda: be.link_counters().rejected_foreign >= 40)
                assert be.status is not None and not be.status.armed and not be.status.offboard
                result = await be.arm(True, timeout_s=0.3)  # the genuine vehicle does not answer
                assert result == -1  # RESULT_TIMEOUT: the attacker's ACKs were not taken
                for _ in range(10):
                    await be.send_heartbeat()
                # exactly the 10 sent after the lock (the one before it went nowhere)
                assert await vehicle.wait_count("HEARTBEAT", 11, timeout_s=0.5) == 10
                attacker.poll()
                assert attacker.received == []
                assert be.transport.dropped_tx >= 1  # type: ignore[union-attr]

    run_async(main(), 30)


def test_udpout_hears_only_its_peer_and_extra_sources(run_async) -> None:
    """udpout: the configured address (given as a host name) is the peer from the start; a
    configured bridge is read; anyone else is dropped and counted."""

    async def main() -> None:
        vtr = await open_transport("udpin://127.0.0.1:0")  # the vehicle's side
        bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        bridge.bind(("127.0.0.1", 0))
        try:
            vport = vtr.local_address[1]  # type: ignore[attr-defined]
            extra = (("127.0.0.1", bridge.getsockname()[1]),)
            async with companion(f"udpout://localhost:{vport}", extra_sources=extra) as be:
                await be.send_heartbeat()
                assert await until(lambda: vtr.recv_nowait() is not None)
                vehicle = Peer(vtr, 1, 1, None, None)
                vehicle.heartbeat()
                assert await until(lambda: be.status is not None)
                odom = vehicle.mav.odometry_encode(
                    1, 1, 12, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [0.0] * 21, [0.0] * 21
                )
                async with peer(port_of(be), 1, 197) as stranger:
                    stranger.send(odom)
                    assert await until(lambda: be.link_counters().rejected_foreign == 1)
                bridge.sendto(bytes(odom.pack(vehicle.mav)), ("127.0.0.1", port_of(be)))
                assert await until(lambda: any(m.get_type() == "ODOMETRY" for m in be.seen))
                counters = be.link_counters()
                assert isinstance(counters, LinkCounters)
                assert (counters.received, counters.sent, counters.rejected_foreign) == (2, 1, 1)
        finally:
            vtr.close()
            bridge.close()

    run_async(main(), 30)


def test_bad_crc_is_dropped_and_counted(run_async) -> None:
    async def main() -> None:
        async with companion() as be, peer(port_of(be), 1, 1) as vehicle:
            vehicle.heartbeat()
            assert await until(lambda: be.status is not None)
            frame = bytearray(vehicle.mav.heartbeat_encode(2, 12, 129, OFFBOARD, 4).pack(vehicle.mav))
            frame[-1] ^= 0xFF  # the CRC's high byte
            vehicle.send_raw(bytes(frame))
            assert await until(lambda: be.link_counters().bad_crc == 1)
            assert be.status is not None and not be.status.armed  # the corrupted frame said armed

    run_async(main(), 20)
