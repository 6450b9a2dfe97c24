"""MAVLink 2 signing, companion side: key files, keygen, and pymavlink-to-pymavlink over
loopback with matching, missing and wrong keys, replays and forged timestamps."""

from __future__ import annotations

import asyncio
import os
import stat

import pytest
from _linkpeers import Peer, companion, peer, port_of, until
from pymavlink.dialects.v20 import common as mavlink

from companion import cli
from companion.link.backend import BackendError
from companion.link.backend_registry import LinkSecurity, make_backend
from companion.link.signing import (
    SIG_BAD,
    SIG_OK,
    SIG_REPLAY,
    SIG_UNSIGNED,
    SignatureVerifier,
    SigningError,
    load_key,
    signing_options,
    timestamp_now,
)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _key_file(tmp_path, data: bytes = KEY, mode: int = 0o600, name: str = "k"):
    p = tmp_path / name
    p.write_bytes(data)
    os.chmod(p, mode)
    return str(p)


# --- key files and keygen ------------------------------------------------------------------


def test_keygen_writes_32_bytes_mode_0600_and_refuses_to_overwrite(tmp_path, capsys) -> None:
    path = tmp_path / "companion.key"
    assert cli.main(["keygen", str(path)]) == 0
    first = path.read_bytes()
    assert len(first) == 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert cli.main(["keygen", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--force" in err and str(path) in err
    assert path.read_bytes() == first  # untouched
    assert cli.main(["keygen", str(path), "--force"]) == 0
    assert path.read_bytes() != first and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["companion.key"]  # no temp file left
    assert load_key(path).secret == path.read_bytes()


def test_key_mode_other_users_refused_group_warned(tmp_path) -> None:
    with pytest.raises(SigningError, match="other users"):
        load_key(_key_file(tmp_path, mode=0o644))
    k = load_key(_key_file(tmp_path, mode=0o640, name="g"))
    assert k.secret == KEY and len(k.warnings) == 1 and "group" in k.warnings[0]
    assert load_key(_key_file(tmp_path, name="ok")).warnings == ()
    assert "secret" not in repr(k) and repr(KEY) not in repr(k)


@pytest.mark.parametrize("size", [0, 31, 33, 40])
def test_key_of_wrong_length_is_one_line_naming_the_file(tmp_path, size: int) -> None:
    path = _key_file(tmp_path, os.urandom(size))
    with pytest.raises(SigningError) as err:
        load_key(path)
    assert str(err.value).startswith(path) and "32 bytes" in str(err.value) and "\n" not in str(err.value)


def test_missing_key_and_require_without_key(tmp_path) -> None:
    with pytest.raises(SigningError, match="cannot read"):
        signing_options(str(tmp_path / "nope"), True)
    with pytest.raises(SigningError, match="needs a key file"):
        signing_options(None, True)
    assert signing_options(None, False) is None
    with pytest.raises(BackendError, match=r"signing: .*nope"):
        make_backend("pymavlink", "udpin://127.0.0.1:0", security=LinkSecurity(str(tmp_path / "nope")))


def test_mavsdk_with_signing_is_one_clear_error(tmp_path) -> None:
    with pytest.raises(BackendError) as err:
        make_backend("mavsdk", "udpin://127.0.0.1:0", security=LinkSecurity(_key_file(tmp_path)))
    assert "mavsdk" in str(err.value) and "signing" in str(err.value) and "\n" not in str(err.value)


# --- the verifier (pure) -------------------------------------------------------------------


def _signed_frames(key: bytes, n: int, ts0: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, ts0
    return [bytes(mav.heartbeat_encode(2, 12, 1, 0, 4).pack(mav)) for _ in range(n)]


def test_verifier_signature_before_timestamp() -> None:
    now = timestamp_now()
    good = _signed_frames(KEY, 3, now)
    v = SignatureVerifier(KEY)
    # a forged frame (wrong key) with a far-future timestamp must not poison the stream
    forged = _signed_frames(OTHER, 1, now + 10**9)[0]
    assert v.check(forged, 1, 1) == SIG_BAD
    assert [v.check(f, 1, 1) for f in good] == [SIG_OK] * 3
    assert v.check(good[1], 1, 1) == SIG_REPLAY  # replayed
    old = _signed_frames(KEY, 1, now - 2 * 60 * 100_000)[0]
    assert SignatureVerifier(KEY).check(old, 1, 1) == SIG_REPLAY  # new stream > 1 min behind
    tampered = bytearray(_signed_frames(KEY, 1, now + 100)[0])
    tampered[12] ^= 0x01  # a payload bit
    assert v.check(bytes(tampered), 1, 1) == SIG_BAD
    unsigned = bytes(bytearray([0xFD, 0, 0]) + bytes(20))
    assert v.check(unsigned, 1, 1) == SIG_UNSIGNED


# --- over loopback ---------------------------------------------------------------------------


def _counts(be) -> tuple[int, int, int]:
    c = be.link_counters()
    return c.bad_signature, c.unsigned_rejected, c.replay_rejected


def test_matching_key_flies_and_companion_signs_all_it_sends(run_async, tmp_path) -> None:
    async def main() -> None:
        async with (
            companion(signing_key_path=_key_file(tmp_path), require_signing=True) as be,
            peer(port_of(be), 1, 1, key=KEY, verify_key=KEY) as vehicle,
        ):
            vehicle.heartbeat()
            assert await until(lambda: be.status is not None)
            for _ in range(5):
                await be.send_heartbeat()
            assert await vehicle.wait_count("HEARTBEAT", 5) == 5
            # pymavlink's parser with the key rejects unsigned or badly signed frames
            assert vehicle.parser.signing.goodsig_count == 5
            assert all(m.get_signed() for m in vehicle.received)
            assert _counts(be) == (0, 0, 0)

    run_async(main(), 30)


def test_missing_key_on_the_sender_is_dropped_when_required(run_async, tmp_path) -> None:
    async def main() -> None:
        async with (
            companion(signing_key_path=_key_file(tmp_path), require_signing=True) as be,
            peer(port_of(be), 1, 1) as vehicle,
        ):  # does not sign
            for _ in range(10):
                vehicle.heartbeat()
            assert await until(lambda: _counts(be) == (0, 10, 0))
            assert be.status is None
            # RADIO_STATUS passes unsigned, as on PX4 (a radio cannot sign); it is held back
            # only because no autopilot heartbeat has locked the udpin link yet
            vehicle.send(vehicle.mav.radio_status_encode(200, 180, 90, 30, 20, 0, 0))
            assert await until(lambda: be.rx_before_lock == 1)
            assert _counts(be) == (0, 10, 0)

    run_async(main(), 30)


@pytest.mark.parametrize("required", [True, False], ids=["required", "not-required"])
def test_wrong_key_is_dropped_counted_and_locks_nothing(run_async, tmp_path, required: bool) -> None:
    """A wrong key is never heard, required or not, and does not take the udpin link: the next
    good sender (signed when signing is required, else unsigned too) is heard."""
    good_key = KEY if required else None

    async def main() -> None:
        async with companion(signing_key_path=_key_file(tmp_path), require_signing=required) as be:
            port = port_of(be)
            async with peer(port, 1, 1, key=OTHER) as wrong:
                for _ in range(8):
                    wrong.heartbeat()
                assert await until(lambda: _counts(be)[0] == 8)
                assert be.status is None and be.rx_messages == 0
            async with peer(port, 1, 1, key=good_key) as good:
                good.heartbeat()
                assert await until(lambda: be.status is not None)
            assert _counts(be) == (8, 0, 0)

    run_async(main(), 30)


def test_replayed_packets_are_rejected(run_async, tmp_path) -> None:
    """An eavesdropper records signed frames and sends them again from the vehicle's address."""

    async def main() -> None:
        async with (
            companion(signing_key_path=_key_file(tmp_path), require_signing=True) as be,
            peer(port_of(be), 1, 1, key=KEY) as vehicle,
        ):
            recorded = [vehicle.heartbeat(armed=False) for _ in range(5)]
            assert await until(lambda: be.rx_messages == 5)
            for frame in recorded:
                vehicle.send_raw(frame)
            assert await until(lambda: _counts(be)[2] == 5)
            assert be.rx_messages == 5
            vehicle.heartbeat()  # the genuine stream goes on
            assert await until(lambda: be.rx_messages == 6)

    run_async(main(), 30)


def test_provision_key_sends_setup_signing_and_sees_signed_heartbeats(run_async, tmp_path) -> None:
    """A vehicle that starts signing once it receives SETUP_SIGNING (as PX4 does)."""
    from companion.commands.provision_key import provision

    key_file = _key_file(tmp_path)

    async def main() -> None:
        from companion.link.transport import open_transport

        vtr = await open_transport("udpin://127.0.0.1:0")
        vehicle = Peer(vtr, 1, 1, None, None)
        got: list[bytes] = []

        async def autopilot() -> None:
            while True:
                for m in vehicle.poll():
                    if m.get_type() == "SETUP_SIGNING" and not got:
                        got.append(bytes(m.secret_key))
                        vehicle.mav.signing.secret_key = bytes(m.secret_key)
                        vehicle.mav.signing.sign_outgoing = True
                        vehicle.mav.signing.timestamp = m.initial_timestamp
                if vtr.remote is not None:  # type: ignore[attr-defined]
                    vehicle.heartbeat()
                await asyncio.sleep(0.02)  # the autopilot's own 50 Hz heartbeat period

        task = asyncio.create_task(autopilot())
        try:
            port = vtr.local_address[1]  # type: ignore[attr-defined]
            ok, line = await provision(key_file, f"udpout://127.0.0.1:{port}", 1, 5.0)
            assert ok, line
            assert got == [KEY]
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            vtr.close()

    run_async(main(), 30)

