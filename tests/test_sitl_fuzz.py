"""Robustness: ≥ 10,000 random and mutated datagrams (corrupt bytes, truncated and unknown
messages, wrong targets, NaN and out-of-range setpoints, command floods), then a normal flight
still works. Seeded, so a failure reproduces."""

from __future__ import annotations

import math
import random

from pymavlink.dialects.v20 import common as mavlink

from companion.link.transport import open_transport
from sitl_sim.server import SitlConfig, SitlServer

Q_LEVEL_EAST = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
NAN, INF = float("nan"), float("inf")


class _Buf:
    def __init__(self) -> None:
        self.out: list[bytes] = []

    def write(self, b: bytes) -> None:
        self.out.append(bytes(b))


def valid_hostile_packets(rng: random.Random) -> list[bytes]:
    """Well-formed packets with hostile content."""
    buf = _Buf()
    mav = mavlink.MAVLink(buf, srcSystem=255, srcComponent=190)
    weird = [NAN, INF, -INF, 1e30, -1e30, 0.0, -1.0, 2.0]
    for _ in range(300):
        w = rng.choice(weird)
        mav.send(
            mav.set_attitude_target_encode(
                rng.randrange(2**32),
                1,
                1,
                rng.randrange(256),
                [w, rng.choice(weird), 0.0, 0.0],
                w,
                w,
                w,
                rng.choice(weird),
            )
        )
        mav.send(
            mav.set_position_target_local_ned_encode(
                0, 1, 1, rng.randrange(16), rng.randrange(4096), *[rng.choice(weird) for _ in range(11)]
            )
        )
        # commands: random ids and NaN/Inf params; arm/mode commands only with unusable params
        cmd = rng.choice([rng.randrange(65536), 400, 176, 511, 512, 21, 22, 510])
        mav.send(
            mav.command_long_encode(
                rng.choice([0, 1, 7]),
                rng.choice([0, 1, 197, 99]),
                cmd,
                0,
                *[rng.choice([NAN, INF, -INF, 1e30]) for _ in range(7)],
            )
        )
        mav.send(
            mav.param_set_encode(
                1,
                1,
                rng.choice([b"COM_OF_LOSS_T", b"NO_SUCH_PARAM", b"SIM_LOCKSTEP", b"\xff\xfe"]),
                rng.choice([NAN, INF, -5.0, 1e9]),
                9,
            )
        )
        mav.send(mav.param_request_read_encode(1, 1, b"", rng.randrange(-5, 32767)))
        mav.send(mav.set_attitude_target_encode(0, 42, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.9))  # other system
        mav.send(mav.timesync_encode(0, rng.randrange(2**63)))
    return buf.out


def mutated(rng: random.Random, packets: list[bytes], n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        p = bytearray(rng.choice(packets))
        op = rng.randrange(5)
        if op == 0:  # flip bytes
            for _ in range(rng.randrange(1, 4)):
                p[rng.randrange(len(p))] ^= 1 << rng.randrange(8)
        elif op == 1:  # truncate
            p = p[: rng.randrange(1, len(p))]
        elif op == 2:  # unknown message id with a "valid looking" header
            p[7:10] = bytes([rng.randrange(256), rng.randrange(256), rng.randrange(256)])
        elif op == 3:  # lie about the length
            p[1] = rng.randrange(256)
        else:  # several packets glued, one damaged
            p = bytearray(b"".join(rng.choice(packets) for _ in range(3)))
            p[rng.randrange(len(p))] = rng.randrange(256)
        out.append(bytes(p))
    return out


def test_fuzz_then_normal_flight(run_async, mav_client) -> None:
    rng = random.Random(1234)
    hostile = valid_hostile_packets(rng)
    datagrams = hostile + mutated(rng, hostile, 6000)
    datagrams += [bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))) for _ in range(3000)]
    datagrams += [
        b"\xfd" + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 20))) for _ in range(500)
    ]
    rng.shuffle(datagrams)
    assert len(datagrams) >= 10_000

    async def main() -> None:
        cfg = SitlConfig(connect="udpin://127.0.0.1:0", seed=5, speed=4.0)
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            fuzz = await open_transport(f"udpout://127.0.0.1:{port}")
            try:
                for i in range(0, len(datagrams), 200):
                    for d in datagrams[i : i + 200]:
                        await fuzz.send(d)
                    t = sim.t_s
                    await sim.wait_for(lambda s, t=t: s.t_s > t, timeout_s=10)  # let it digest, on its clock
            finally:
                fuzz.close()
            assert sim._task is not None and not sim._task.done()
            assert sim.rx_bad > 1000 and not sim.armed
            assert math.isfinite(sim.params["COM_OF_LOSS_T"]) and sim.params["COM_OF_LOSS_T"] == 1.0
            # a normal flight afterwards
            client = await open_transport(f"udpout://127.0.0.1:{port}")
            async with mav_client(client) as c:
                assert (await c.command(176, 1, 6)).result == 0
                t0 = None
                armed = False
                while True:
                    m = await c.wait(lambda m: m.get_type() == "ATTITUDE_QUATERNION", 5)
                    c.attitude_target(m.time_boot_ms, Q_LEVEL_EAST, 0.6 if armed else 0.0)
                    await c.flush()
                    t0 = sim.t_s if t0 is None else t0
                    if not armed and sim.t_s - t0 > 1.1:
                        assert (await c.command(400, 1)).result == 0
                        armed = True
                    if sim.plant.state.uav_pos_enu_m[2] > 1.0:
                        break
                    assert sim.t_s - t0 < 10, "did not climb"
                assert sim.flight_mode == "OFFBOARD" and sim.armed

    run_async(main(), 120)
