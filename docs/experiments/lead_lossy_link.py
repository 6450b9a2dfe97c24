"""paper_sim1 over a bad radio (issue 12: 20 % loss both ways, 20 ms ± 5 ms latency, real time)
on the bundled simulator, by attitude lead: the setpoint-rate lead (`lead`, now), the
controllers' designed feed-forward led through MC_*_P (`designed`, before), none.

    python docs/experiments/lead_lossy_link.py SEEDS MODES     e.g. 1,2,3,4 lead,designed,none

Prints one line per flight: mode, seed, completed, reason, Track load error RMS / max (m)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

from companion.app import offboard
from companion.app.run import run_fly
from companion.flight.step import MissionStep, StepOutput
from companion.link import boundary as bd
from companion.mission.load import load_mission
from sitl_sim.plant.faults import FaultConfig
from sitl_sim.server import SitlConfig, SitlServer

MISSION = Path(__file__).resolve().parents[2] / "config" / "missions" / "paper_sim1.yaml"


class DesignedLeadStep(MissionStep):
    """The code before the fix: the controller's designed feed-forward through attitude_lead."""

    def step(self, state):  # type: ignore[no-untyped-def]
        gains, self.rate_ff = self.lead_gains, "none"
        out = super().step(state)
        self.rate_ff = "lead"
        c = out.mode_step.command
        if gains is None:
            return out
        q = bd.attitude_lead(bd.normalize_quat(c.quat_wxyz), c.body_rate_ff_flu_rad_s, gains)
        sp = bd.attitude_target_from_command(dataclasses.replace(c, quat_wxyz=q), self.mapper)
        return StepOutput(out.mode_step, sp, out.transitions)


async def one(seed: int, mode: str, out: Path) -> str:
    cfg = SitlConfig(connect="udpin://127.0.0.1:0", seed=seed,
                     faults=FaultConfig(loss_pct=20.0, latency_ms=20.0, jitter_ms=5.0))
    offboard.MissionStep = DesignedLeadStep if mode == "designed" else MissionStep  # type: ignore[misc]

    def on_app(app: offboard.OffboardApp) -> None:
        app.state.opts.rate_ff = "none" if mode == "none" else "lead"

    async with SitlServer(cfg) as sim:
        port = sim.local_address[1]
        res = await run_fly(load_mission(MISSION), connect=f"udpout://127.0.0.1:{port}", out_dir=out,
                            on_app=on_app, progress=lambda _line: None)
    s = json.loads((out / "summary.json").read_text())
    tr = s.get("track") or {}
    rms, mx = tr.get("load_pos_err_rms_m"), tr.get("load_pos_err_max_m")
    return (f"{mode} seed {seed}: completed {res.completed} ({res.reason[:60]}); track rms "
            f"{rms if rms is None else round(rms, 4)} max {mx if mx is None else round(mx, 4)}")


def main() -> None:
    seeds = [int(x) for x in sys.argv[1].split(",")]
    modes = sys.argv[2].split(",")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for mode in modes:
                line = asyncio.run(one(seed, mode, Path(tmp) / f"{mode}-{seed}"))
                sys.stdout.write(line + "\n")
                sys.stdout.flush()


if __name__ == "__main__":
    main()
