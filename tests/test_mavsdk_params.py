"""MAVSDK backend parameter reads: one missing parameter must not starve the others.

MAVSDK queues single parameter reads and retries a missing one for seconds (6 s for
SIM_LOCKSTEP on a real PX4), so reads capped at 1 s each behind it all came back empty. The
fake here is MAVSDK's param plugin as the backend sees it: one queue, a missing name holding
it for `missing_s`. No MAVSDK needed."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

from companion.link.mavsdk_backend import MavsdkBackend

PX4_PARAMS = {"MPC_THR_HOVER": 0.37, "MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8}


class QueuedParams:
    def __init__(self, *, list_works: bool = True, missing_s: float = 1.5) -> None:
        self.queue = asyncio.Lock()
        self.list_works = list_works
        self.missing_s = missing_s
        self.single_reads: list[str] = []
        self.list_reads = 0

    async def get_param_float(self, name: str) -> float:
        # MAVSDK runs the request in a thread: a caller that stops waiting does not stop it
        return await asyncio.shield(asyncio.ensure_future(self._serve(name)))

    async def _serve(self, name: str) -> float:
        async with self.queue:  # MAVSDK serves one request at a time
            self.single_reads.append(name)
            if name not in PX4_PARAMS:
                await asyncio.sleep(self.missing_s)  # MAVSDK's own retries of a missing name
                raise RuntimeError("ParamResult.TIMEOUT")
            return PX4_PARAMS[name]

    async def get_param_int(self, name: str) -> int:
        raise RuntimeError("ParamResult.WRONG_TYPE")

    async def get_all_params(self) -> SimpleNamespace:
        self.list_reads += 1
        async with self.queue:
            if not self.list_works:
                raise RuntimeError("ParamResult.TIMEOUT")
            await asyncio.sleep(0)
            floats = [SimpleNamespace(name=k, value=v) for k, v in PX4_PARAMS.items()]
            return SimpleNamespace(int_params=[SimpleNamespace(name="SYS_AUTOSTART", value=4001)],
                                   float_params=floats, custom_params=[])


def _backend(fake: QueuedParams) -> MavsdkBackend:
    b = MavsdkBackend("udpin://127.0.0.1:14540", param_budget_s=5.0)
    b._param = fake  # the plugin open() would create
    return b


async def _preflight_reads(b: MavsdkBackend) -> list[float | None]:
    # the app's order: the simulator's identity first (absent on a real PX4), then the rest
    names = ["SIM_LOCKSTEP", "MPC_THR_HOVER", "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "SYS_AUTOSTART"]
    return [await b.read_param(n, 0.3) for n in names]


def test_a_missing_parameter_does_not_starve_the_reads_behind_it(run_async):
    fake = QueuedParams()
    b = _backend(fake)
    got = run_async(_preflight_reads(b), timeout_s=10)
    assert got == [None, 0.37, 6.5, 6.5, 2.8, 4001.0]
    assert fake.list_reads == 1 and fake.single_reads == []  # one list, no queued single reads


def test_without_a_parameter_list_single_reads_still_answer(run_async):
    fake = QueuedParams(list_works=False, missing_s=0.05)
    b = _backend(fake)
    got = run_async(_preflight_reads(b), timeout_s=10)
    assert got[1:5] == [0.37, 6.5, 6.5, 2.8]
    assert got[0] is None
