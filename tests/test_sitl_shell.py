"""The simulator's shell parts on their own, without an event loop: the outbox (latency, the
undelayed lockstep marker, coalescing), STATUSTEXT (chunks, the GCS gate, the once-a-second
warning) and the parameter handlers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.link.transport import memory_pair
from sitl_sim.plant.faults import FaultConfig, FaultInjector
from sitl_sim.shell.outbox import Outbox
from sitl_sim.shell.param_protocol import GAIN_NAMES, ParamProtocol, simulator_param_specs
from sitl_sim.shell.shared import WireCounters
from sitl_sim.shell.statustext import StatusTexts
from sitl_sim.wire.fastpack import Writer
from sitl_sim.wire.params import ParamTable


@dataclass
class FakeTime:
    t_s: float = 0.0


class Peer:
    """The other end of the outbox's transport: every datagram and message it got."""

    def __init__(self, tr: Any) -> None:
        self.tr = tr
        self.datagrams: list[bytes] = []
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list[Any] = []

    def read(self) -> list[Any]:
        while (d := self.tr.recv_nowait()) is not None:
            self.datagrams.append(d)
            self.messages += self.parser.parse_buffer(d) or []
        return self.messages


def _outbox(latency_ms: float = 0.0) -> tuple[Outbox, FakeTime, Any, Peer]:
    a, b = memory_pair()
    time = FakeTime()
    faults = FaultInjector(FaultConfig(latency_ms=latency_ms))
    box = Outbox(time, faults, np.random.default_rng(0), WireCounters(), lambda: a)
    mav = mavlink.MAVLink(Writer(box.out), srcSystem=1, srcComponent=1)
    return box, time, mav, Peer(b)


def test_latency_holds_packets_until_their_sim_time_but_not_the_marker() -> None:
    box, time, mav, peer = _outbox(latency_ms=20.0)
    mav.send(mav.system_time_encode(1, 1))
    with box.undelayed():
        mav.send(mav.system_time_encode(2, 2))
    box.flush()
    assert [m.time_boot_ms for m in peer.read()] == [2]  # only the marker went out
    time.t_s = 0.019
    box.flush_delayed()
    box.flush()
    assert len(peer.read()) == 1
    time.t_s = 0.020
    box.flush_delayed()
    box.flush()
    assert [m.time_boot_ms for m in peer.read()] == [2, 1]
    assert box.counters.tx_messages == 2


def test_packets_are_coalesced_up_to_the_datagram_limit() -> None:
    box, _, mav, peer = _outbox()
    sizes = []
    for i in range(100):
        msg = mav.system_time_encode(i, i)
        mav.send(msg)
        sizes.append(len(msg.get_msgbuf()))
    peer.read()
    assert peer.datagrams  # flushed on its own once a datagram is full...
    assert all(1200 <= len(d) < 1200 + max(sizes) for d in peer.datagrams)
    box.flush()  # ...and the rest on flush
    assert [m.time_boot_ms for m in peer.read()] == list(range(100))
    assert sum(map(len, peer.datagrams)) == sum(sizes) and len(peer.datagrams[-1]) < 1200
    assert box.counters.tx_messages == 100
    box.set_datagram(False)
    assert box.tx_limit == 4096


def test_statustext_waits_for_a_gcs_chunks_long_texts_and_rate_limits_warnings() -> None:
    box, time, mav, peer = _outbox()
    texts = StatusTexts(time, mav, gcs_only=True)
    texts.send(6, "before any GCS")
    texts.gcs_seen = True
    texts.send(6, "y" * 120)
    texts.warn_refused("k", "refused")
    time.t_s = 0.5
    texts.warn_refused("k", "refused")  # within a second: kept, not sent again
    time.t_s = 1.0
    texts.warn_refused("k", "refused")
    box.flush()
    sent = [(m.id, m.chunk_seq, m.text) for m in peer.read()]
    assert sent == [
        (1, 0, "y" * 50),
        (1, 1, "y" * 50),
        (1, 2, "y" * 20),
        (0, 0, "refused"),
        (0, 0, "refused"),
    ]
    assert [t for _, _, t in texts.sent] == ["before any GCS", "y" * 120, "refused", "refused"]


def test_param_set_refuses_read_only_and_unknown_names_and_reports_gain_changes() -> None:
    box, _, mav, peer = _outbox()
    specs = simulator_param_specs(0.4, lockstep=True, lockstep_rate_hz=100.0, load_compid=197)
    table = ParamTable(specs, {})
    warnings: list[str] = []
    gain_changes: list[int] = []
    proto = ParamProtocol(table, mav, lambda key, text: warnings.append(text), lambda: gain_changes.append(1))
    gain = sorted(GAIN_NAMES)[0]
    client = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for name, value in ((gain, 3.0), ("SIM_LOCKSTEP", 0.0), ("NOPE", 1.0)):
        msg = client.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        proto.on_set(mavlink.MAVLink(None).decode(bytearray(msg.pack(client))))
    box.flush()
    answers = [(m.param_id, m.param_value) for m in peer.read()]
    assert answers[0] == (gain, 3.0) and answers[1][0] == "SIM_LOCKSTEP"  # the kept value
    assert len(answers) == 2  # no answer for an unknown name, as PX4
    assert table.values[gain] == 3.0 and table.values["SIM_LOCKSTEP"] == 1.0
    assert gain_changes == [1]
    assert warnings == ["Parameter SIM_LOCKSTEP: read-only", "Parameter NOPE not found"]
