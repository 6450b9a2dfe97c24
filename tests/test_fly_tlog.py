"""The .tlog format: 8-byte big-endian µs timestamps + raw packets, readable by pymavlink."""

from __future__ import annotations

import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.link.tlog import TlogWriter, read_tlog


def test_tlog_round_trip_and_mavutil_reads_it(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "flight.tlog"
    pkts = []
    with TlogWriter(path) as tl:
        for i in range(20):
            m = mav.attitude_quaternion_encode(i * 10, 1.0, 0.0, 0.0, 0.0, 0.1 * i, 0.0, 0.0, [0, 0, 0, 0])
            b = m.pack(mav)
            pkts.append(b)
            tl.write(b, t_unix_s=1_700_000_000.0 + i * 0.01)
        hb = mav.heartbeat_encode(2, 12, 1, 0, 3)
        tl.write(hb.pack(mav), t_unix_s=1_700_000_000.5)
        assert tl.packets_written == 21
    assert tl.closed
    raw = path.read_bytes()
    (t0,) = struct.unpack(">Q", raw[:8])
    assert t0 == 1_700_000_000_000_000
    entries = read_tlog(path)
    assert [p for _, p in entries[:20]] == pkts
    assert entries[20][0] == 1_700_000_000.5
    # pymavlink's own log reader (what mavlogdump.py uses) sees every message with our stamps
    mlog = mavutil.mavlink_connection(str(path), dialect="common")
    got = []
    try:
        while True:
            m = mlog.recv_match()
            if m is None:
                break
            got.append((m.get_type(), round(m._timestamp, 3)))
    finally:
        mlog.close()
    assert len(got) == 21
    assert got[0] == ("ATTITUDE_QUATERNION", 1_700_000_000.0)
    assert got[-1] == ("HEARTBEAT", 1_700_000_000.5)


def test_tlog_flushes_within_the_interval_and_close_is_idempotent(tmp_path):
    path = tmp_path / "x.tlog"
    tl = TlogWriter(path, flush_interval_s=0.0)  # flush on every write
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    tl.write(mav.heartbeat_encode(2, 12, 1, 0, 3).pack(mav))
    # visible to another reader before close: an interrupt loses nothing already flushed
    assert len(read_tlog(path)) == 1
    tl.close()
    tl.close()
    tl.write(b"\xfd")  # ignored after close
    assert len(read_tlog(path)) == 1


def test_mavlogdump_script_reads_it(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    import pymavlink

    tool = Path(pymavlink.__file__).parent / "tools" / "mavlogdump.py"
    path = tmp_path / "f.tlog"
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(path) as tl:
        for i in range(3):
            tl.write(mav.heartbeat_encode(2, 12, 1, i, 3).pack(mav), t_unix_s=1_700_000_000.0 + i)
    out = subprocess.run(
        [sys.executable, str(tool), "--dialect", "common", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert out.count("HEARTBEAT") == 3
