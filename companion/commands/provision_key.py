"""`companion provision-key FILE --connect URL [--timeout S]`: give an autopilot a signing key.

Sends SETUP_SIGNING (key + initial timestamp; PX4 stores them in `mavlink/.secret` of its
working folder) over URL, which must be a link the user trusts: the key crosses it in clear,
e.g. USB serial or a cable, never a shared radio or network. Then it listens with the key and
reports whether the autopilot's heartbeats arrive signed with it. Exit codes: 0 the autopilot
signs with the key, 1 no heartbeat or no signed heartbeat within the timeout, 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from companion.link.pymavlink_backend import PymavlinkBackend


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the 32-byte key file (companion keygen)")
    parser.add_argument("--connect", metavar="URL", required=True, help="a link you trust to the autopilot")
    parser.add_argument("--sysid", type=int, default=1, help="the autopilot's system id (default 1)")
    parser.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="seconds to wait for each step (default 10)"
    )


def run(args: argparse.Namespace) -> int:
    from companion.link.backend import BackendError
    from companion.link.signing import SigningError, load_key

    try:
        key = load_key(args.file)
    except SigningError as exc:
        print(f"companion provision-key: {exc}", file=sys.stderr)
        return 2
    for warning in key.warnings:
        print(f"companion provision-key: warning: {warning}", file=sys.stderr)
    try:
        ok, line = asyncio.run(provision(args.file, args.connect, args.sysid, args.timeout))
    except BackendError as exc:
        print(f"companion provision-key: {exc}", file=sys.stderr)
        return 2
    print(line)
    return 0 if ok else 1


async def provision(key_file: str, url: str, sysid: int, timeout_s: float) -> tuple[bool, str]:
    """Send the key over `url`, then check that the autopilot signs with it; (ok, one line)."""
    from companion.link.pymavlink_backend import PymavlinkBackend
    from companion.link.signing import load_key, timestamp_now

    key = load_key(key_file)
    plain = PymavlinkBackend(url, vehicle_sysid=sysid)
    await plain.open()
    try:
        rx = asyncio.create_task(_run_with_heartbeat(plain))
        try:
            if not await plain.wait_status(lambda s: True, timeout_s):
                return False, f"no heartbeat from sysid {sysid} on {url} within {timeout_s:.0f} s"
            for _ in range(3):  # no ACK exists for SETUP_SIGNING: send it a few times
                await plain.send_setup_signing(key.secret, timestamp_now())
                await asyncio.sleep(0.05)
        finally:
            rx.cancel()
            await asyncio.gather(rx, return_exceptions=True)
    finally:
        await plain.close()
    signed = PymavlinkBackend(url, vehicle_sysid=sysid, signing_key_path=key_file, require_signing=True)
    await signed.open()
    try:
        rx = asyncio.create_task(_run_with_heartbeat(signed))
        try:
            if await signed.wait_status(lambda s: True, timeout_s):
                return True, f"sysid {sysid} now signs with the key in {key_file}"
            c = signed.link_counters()
            return False, (
                f"key sent, but no heartbeat signed with it within {timeout_s:.0f} s "
                f"(unsigned {c.unsigned_rejected}, bad signature {c.bad_signature})"
            )
        finally:
            rx.cancel()
            await asyncio.gather(rx, return_exceptions=True)
    finally:
        await signed.close()


async def _run_with_heartbeat(backend: PymavlinkBackend) -> None:
    """The receive loop plus a 2 Hz GCS heartbeat: an autopilot on a listening port (udpin
    on its side) learns where to answer only once the companion speaks."""

    async def beat() -> None:
        while True:
            await backend.send_heartbeat()
            await asyncio.sleep(0.5)

    hb = asyncio.create_task(beat())
    try:
        await backend.run()
    finally:
        hb.cancel()
        await asyncio.gather(hb, return_exceptions=True)
