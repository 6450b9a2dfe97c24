"""The whole `companion fly` run: the bundled simulator (when no --connect), the backend, the
logs (.tlog, run.csv, summary.json, closed on every exit path) and the `OffboardApp`."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.app.offboard import EXTRA_COLUMNS, OffboardApp
from companion.app.options import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    FlyError,
    FlyOptions,
    FlyResult,
)
from companion.link.backend import Backend, BackendError
from companion.link.tlog import TlogWriter
from companion.mission.schema import Mission

if TYPE_CHECKING:
    from sitl_sim.server import SitlConfig

log = logging.getLogger(__name__)


# --- the whole `companion fly` run: bundled simulator, backend, logs -----------------------------


async def run_fly(
    mission: Mission,
    *,
    connect: str | None,
    backend: str = "pymavlink",
    rate_hz: float | None = None,
    out_dir: Path,
    real_hardware: bool = False,
    realtime: bool = False,
    progress: Callable[[str], None] | None = None,
    sim_config: Any = None,
    on_app: Callable[[OffboardApp], None] | None = None,
    target_system: int = 1,
) -> FlyResult:
    """Fly `mission` at `connect` (or on the bundled simulator when None) and write the logs.

    The bundled simulator runs in this process on 127.0.0.1 with an ephemeral UDP port; with the
    pymavlink backend it runs in lockstep at the control rate (docs/fly.md), with MAVSDK (or
    `realtime=True`) in real time. `on_app` is called with the app once it exists (tests use it
    to interrupt or inspect a flight). `rate_hz` None: the mission's `sim.control_rate_hz`.
    `target_system`: the autopilot's MAVLink system id (1; PX4 SITL instance N is N + 1)."""
    from companion.app.run_dir import RunDirError, keep_earlier_run
    from companion.link.backend_registry import LinkSecurity, make_backend
    from companion.link.signing import SigningError, load_key
    from companion.logs.runlog import RunLog

    say = progress or (lambda line: log.info("%s", line))
    out_dir = Path(out_dir)
    try:
        earlier = keep_earlier_run(out_dir)
    except RunDirError as exc:  # nothing written yet: the earlier run stays where it was
        return FlyResult(False, EXIT_ERROR, str(exc), out_dir=out_dir)
    if earlier is not None:
        say(f"the earlier run's logs in {out_dir} were moved to {earlier}")
    tlog = TlogWriter(out_dir / "flight.tlog")
    if rate_hz is None:
        rate_hz = mission.sim.control_rate_hz
    runlog = RunLog(
        out_dir,
        extra_columns=EXTRA_COLUMNS,
        meta={"controller": mission.controller.type, "mission_name": mission.name},
    )
    result: FlyResult | None = None
    sim_cm: Any = None
    sim_server: Any = None
    be: Backend | None = None
    sign = mission.link.signing
    security = LinkSecurity(
        signing_key_path=sign.key_file if sign is not None else None,
        require_signing=sign.require if sign is not None else False,
    )
    t_wall0 = time.perf_counter()
    try:
        opts = FlyOptions(
            out_dir=out_dir,
            rate_hz=rate_hz,
            real_hardware=real_hardware,
            bundled=connect is None,
            max_flight_s=mission.sim.duration_max_s,
            target_system=target_system,
        )
        if connect is None:
            from sitl_sim.server import SitlConfig, SitlServer

            lockstep = backend == "pymavlink" and not realtime
            cfg = sim_config or bundled_sim_config(mission, rate_hz=rate_hz, lockstep=lockstep)
            if sign is not None and sim_config is None:  # the bundled simulator shares the key
                try:
                    cfg = dataclasses.replace(cfg, signing_key=load_key(sign.key_file).secret)
                except SigningError as exc:
                    raise FlyError(f"link.signing: {exc}", EXIT_USAGE) from exc
            sim_cm = SitlServer(cfg)
            sim = sim_server = await sim_cm.__aenter__()
            host, port = sim.local_address
            connect = f"udpout://127.0.0.1:{port}"
            say(
                f"bundled simulator on udp 127.0.0.1:{port} "
                f"({'lockstep' if cfg.lockstep else 'real time'}, load compid {cfg.load_compid})"
            )
            del host, SitlConfig
        try:
            be = make_backend(backend, connect, tlog=tlog, security=security)
        except BackendError as exc:
            raise FlyError(str(exc), EXIT_USAGE) from exc
        be.vehicle_sysid = opts.target_system  # before open(): every filter and target uses it
        try:
            await be.open()
        except BackendError as exc:
            raise FlyError(str(exc)) from exc
        try:
            app = OffboardApp(mission, be, opts, progress=say, runlog=runlog)  # the backend writes the tlog
            if on_app is not None:
                on_app(app)
            result = await app.run()
        finally:
            await be.close()
    except FlyError as exc:
        result = FlyResult(False, exc.exit_code, str(exc))
    except asyncio.CancelledError:
        result = FlyResult(False, EXIT_INTERRUPTED, "cancelled")
        raise
    finally:
        if sim_cm is not None:
            with contextlib.suppress(Exception):
                await sim_cm.__aexit__(None, None, None)
        res = result or FlyResult(False, EXIT_ERROR, "fly ended by an unexpected error")
        summary = runlog.summarize(
            completed=res.completed,
            reason=res.reason,
            wall_time_s=time.perf_counter() - t_wall0,
            extra={
                "exit_code": res.exit_code,
                "fly": res.stats,
                "backend": backend,
                "control_rate_hz": res.stats.get("control_rate_hz", rate_hz),
                "connect": connect,
                "link": link_summary(be, res.stats, security, sim_server),
                **({"earlier_run_moved_to": str(earlier)} if earlier is not None else {}),
            },
        )
        res.summary = runlog.close(summary)
        res.out_dir = out_dir
        tlog.close()
        result = res
    return result


def link_summary(
    backend: Backend | None, stats: dict[str, Any], security: Any, sim: Any = None
) -> dict[str, Any]:
    """`summary.json`'s `link`: what went out and came in, what was refused and why, and the
    rate the control loop achieved (companion.logs.summary.link_section names the fields)."""
    from companion.logs.summary import link_section

    counters = backend.link_counters() if backend is not None else None
    return link_section(
        counters,
        setpoints_sent=stats.get("setpoints_sent", backend.sent_setpoints if backend is not None else 0),
        setpoints_received=None if sim is None else sim.setpoints_received,
        load_rejected=dict(stats.get("load_rejected", {}) or {}),
        rate_requested_hz=stats.get("control_rate_hz"),
        rate_achieved_hz=stats.get("control_rate_vehicle_hz"),
        telemetry_rates=stats.get("telemetry_rates"),
        signing=security.signing_key_path is not None,
        require_signing=bool(security.require_signing),
    )


def bundled_sim_config(mission: Mission, *, rate_hz: float, lockstep: bool) -> SitlConfig:
    """The in-process simulator for `fly` without --connect: the mission's vehicle and scenario."""
    from sitl_sim.server import SitlConfig

    cfg = SitlConfig(
        connect="udpin://127.0.0.1:0",
        lockstep=lockstep,
        lockstep_rate_hz=rate_hz,
        seed=mission.sim.seed,
        vehicle=mission.vehicle,
        scenario=mission.scenario,
        load_compid=mission.link.load_compid,
    )
    # in lockstep the load state comes with every period, as the vehicle's does
    return dataclasses.replace(cfg, load_rate_hz=rate_hz) if lockstep else cfg
