"""Backend helpers: STATUSTEXT joining, PX4 integer parameters, heartbeat status, MAVSDK adapter."""

from __future__ import annotations

import json
import math
import struct

import pytest

from companion.link.backend import StatusTextJoiner, VehicleStatus, param_value, px4_mode_name
from companion.link.intake import StateIntake
from companion.link.mavsdk_backend import _DirectMessage, _fix


def test_statustext_chunks_are_joined():
    j = StatusTextJoiner()
    assert j.feed(6, "short line") == "short line"  # id 0: not chunked
    a, b = "x" * 50, "tail"
    assert j.feed(3, a, msg_id=7, chunk_seq=0) is None
    assert j.feed(3, "other\x00\x00", msg_id=8, chunk_seq=0) == "other"  # interleaved id, one chunk
    assert j.feed(3, b, msg_id=7, chunk_seq=1) == a + b


def test_px4_integer_parameters_are_decoded_bytewise():
    raw = struct.unpack("<f", struct.pack("<i", 197))[0]
    assert raw < 1e-30  # what a naive float() reader would take as the value
    assert param_value(raw, 6) == 197.0  # MAV_PARAM_TYPE_INT32
    assert param_value(0.37, 9) == pytest.approx(0.37)  # REAL32 untouched
    assert param_value(struct.unpack("<f", struct.pack("<i", -3))[0], 6) == -3.0


def test_mode_names_and_status():
    assert px4_mode_name(6, 0) == "OFFBOARD"
    assert px4_mode_name(4, 3) == "HOLD" and px4_mode_name(4, 6) == "LAND"
    st = VehicleStatus(0.0, True, 6, 0, 4, 12, 2)
    assert st.offboard and st.mode_name == "OFFBOARD"


def test_mavsdk_raw_message_adapter_feeds_the_same_intake():
    fields = json.loads(
        '{"time_usec": 2000000, "frame_id": 1, "child_frame_id": 1, "x": 1.0, "y": 2.0, "z": -0.5,'
        ' "q": [1.0, 0.0, 0.0, 0.0], "vx": 0.1, "vy": 0.2, "vz": -0.3, "rollspeed": 0.0, "pitchspeed": 0.0,'
        ' "yawspeed": 0.0, "pose_covariance": [null, 0.0], "velocity_covariance": [null], "reset_counter": 0,'
        ' "estimator_type": 6, "quality": 100}'
    )
    fields = {k: _fix(v) for k, v in fields.items()}
    assert math.isnan(fields["pose_covariance"][0])
    msg = _DirectMessage("ODOMETRY", 1, 197, fields)
    assert msg.get_type() == "ODOMETRY" and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 197
    it = StateIntake(load_compid=197, clock=lambda: 0.0)
    assert it.handle(msg) == "load"
    assert it._load.pos_enu_m == pytest.approx((2.0, 1.0, 0.5))
    assert it._load.vel_enu_m_s == pytest.approx((0.2, 0.1, 0.3))


def test_backend_registry_builds_by_name_and_rejects_unknown_kinds():
    from companion.link.backend import Backend, BackendError
    from companion.link.backend_registry import BACKENDS, make_backend
    from companion.link.pymavlink_backend import PymavlinkBackend

    assert sorted(BACKENDS) == ["mavsdk", "pymavlink"]
    be = make_backend("pymavlink", "udpout://127.0.0.1:14540")
    assert isinstance(be, PymavlinkBackend) and isinstance(be, Backend)
    with pytest.raises(BackendError) as info:
        make_backend("ardupilot", "udpout://127.0.0.1:14540")
    assert str(info.value) == "--backend: unknown backend 'ardupilot' (choose pymavlink or mavsdk)"
    with pytest.raises(TypeError):
        BACKENDS["x"] = BACKENDS["pymavlink"]  # type: ignore[index]


def test_backend_registry_imports_an_implementation_only_when_asked():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from companion.mission.schema import BACKENDS as KINDS\n"  # the mission's list is the registry's
        "assert 'asyncio' not in sys.modules and 'companion.link.backend' not in sys.modules\n"
        "from companion.link.backend_registry import BACKENDS, make_backend\n"
        "assert KINDS == tuple(BACKENDS)\n"
        "assert 'companion.link.pymavlink_backend' not in sys.modules\n"
        "assert 'companion.link.mavsdk_backend' not in sys.modules\n"
        "make_backend('pymavlink', 'udpout://127.0.0.1:14540')\n"
        "assert 'companion.link.pymavlink_backend' in sys.modules\n"
        "assert 'companion.link.mavsdk_backend' not in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
