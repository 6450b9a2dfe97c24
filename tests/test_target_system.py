"""`companion fly --target-system N`: the companion talks to an autopilot whose MAVLink system id
is not 1 (PX4 SITL instance N is sysid N + 1; tests/test_px4_sitl.py flies real PX4 instance 8
with it). Here: the stand-in at another sysid, and the option's validation."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from helpers import REPO

from companion.app import options, run
from companion.mission.load import load_mission
from sitl_sim.server import SitlConfig, SitlServer

SIM1 = REPO / "config" / "missions" / "paper_sim1.yaml"


def _args(*argv: str) -> argparse.Namespace:
    from companion.commands import fly

    parser = argparse.ArgumentParser()
    fly.configure(parser)
    return parser.parse_args([str(SIM1), *argv])


@pytest.mark.parametrize("bad", ["0", "256", "two"])
def test_a_bad_target_system_is_one_line_naming_the_option(bad: str) -> None:
    from companion.commands.fly import resolve

    s = resolve(_args("--target-system", bad), load_mission(SIM1))
    assert isinstance(s, str) and s.startswith("--target-system:") and "\n" not in s


def test_the_default_target_is_sysid_1() -> None:
    assert _args().target_system == 1 and options.FlyOptions(out_dir=Path(".")).target_system == 1


def test_fly_reaches_an_autopilot_at_another_sysid_only_when_targeted(  # type: ignore[no-untyped-def]
        tmp_path: Path, run_async) -> None:
    mission = load_mission(SIM1)

    async def go(target: int) -> options.FlyResult:
        cfg = SitlConfig(connect="udpin://127.0.0.1:0", lockstep=True, lockstep_rate_hz=100.0, seed=0,
                         sysid=7)
        async with SitlServer(cfg) as sim:
            port = sim.local_address[1]
            return await run.run_fly(mission, connect=f"udpout://127.0.0.1:{port}",
                                     out_dir=tmp_path / f"to{target}", target_system=target)

    res = run_async(go(7), timeout_s=90)
    assert res.completed, res.reason
    assert res.summary["track"]["load_pos_err_max_m"] < mission.limits.track_error_max_m
    # sysid 1 asked, sysid 7 there: no vehicle is found (FlyOptions.heartbeat_timeout_s, 10 s of
    # wall clock), and the run says so
    res = run_async(go(1), timeout_s=60)
    assert not res.completed and res.exit_code == options.EXIT_ERROR and "no heartbeat" in res.reason
