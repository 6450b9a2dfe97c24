"""The `sitl-sim` command: the bundled PX4 stand-in on a MAVLink link (docs/sitl.md).

    sitl-sim [--vehicle YAML] [--scenario YAML] [--connect URL] [--speed X | --lockstep]
             [--seed N] [fault flags] ...

Argument parsing is in `build_parser()` / `config_from_args()` so tests can call them. Bad input
gives one line on stderr (``file:line: field: what is wrong`` for YAML) and exit code 2; a link
that cannot be opened gives exit code 1. SIGINT and SIGTERM stop the simulator cleanly (exit 0).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import math
import signal
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn, Protocol, TypeVar

from companion.commands.argtypes import non_negative_number, positive_number
from sitl_sim import __version__

if TYPE_CHECKING:  # for annotations only: the server is imported when a command runs
    from sitl_sim.server import SitlConfig, SitlServer


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


_T = TypeVar("_T")


def _wrap(fn: Callable[[str], _T]) -> Callable[[str], _T]:
    """An argparse `type=` that reports a ValueError as argparse's one-line usage error."""

    def parse(text: str) -> _T:
        try:
            return fn(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = fn.__name__
    return parse


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ValueError(f"--param: expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise ValueError(f"--param {name}: {value!r} is not a number") from None


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--home: expected LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise ValueError(f"--home: {text!r} out of range")
    return lat, lon, alt


# a numeric option: flag, checker (float or int), default, metavar, help
_NumberOption = tuple[str, Callable[[str], float], float, str, str]


class _ArgumentContainer(Protocol):  # a parser or an argument group
    def add_argument(self, *names: str, **how: Any) -> Any: ...


def _add_numbers(group: _ArgumentContainer, *options: _NumberOption) -> None:
    for flag, check, default, metavar, text in options:
        group.add_argument(flag, type=check, default=default, metavar=metavar, help=text)


def _add_repeatable(
    group: _ArgumentContainer, flag: str, parse: Callable[[str], object], metavar: str, text: str
) -> None:
    """An option that may be given several times, each value checked by ``parse``."""
    group.add_argument(flag, type=_wrap(parse), action="append", default=[], metavar=metavar, help=text)


def build_parser() -> argparse.ArgumentParser:
    from sitl_sim.plant.faults import parse_blackout, parse_gust, parse_motor

    p = _Parser(prog="sitl-sim", description="PX4-like MAVLink simulator of a quadrotor with a slung load")
    p.add_argument("--version", action="version", version=f"cargo-dq sitl-sim {__version__}")
    p.add_argument(
        "--vehicle", metavar="YAML", help="vehicle parameters (default: config/vehicles/paper_table1.yaml)"
    )
    p.add_argument("--scenario", metavar="YAML", help="initial placement (default: Table I start)")
    p.add_argument(
        "--connect",
        metavar="URL",
        default="udpout://127.0.0.1:14540",
        help="udpout://HOST:PORT (default udpout://127.0.0.1:14540), udpin://HOST:PORT, "
        "serial:///dev/PATH:BAUD or tcpin://HOST:PORT",
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument(
        "--speed", type=positive_number, default=1.0, metavar="X", help="X times real time (default 1)"
    )
    clock.add_argument(
        "--lockstep", action="store_true", help="advance one period per client setpoint (docs/lockstep.md)"
    )
    _add_numbers(
        p,
        ("--lockstep-rate", positive_number, 100.0, "HZ", "lockstep period rate (100)"),
        (
            "--lockstep-timeout", positive_number, 1.0, "S",
            "wall seconds without a setpoint before falling back to real time (1.0)",
        ),
        ("--seed", int, 0, "N", "random seed (default 0)"),
        ("--tick-rate", positive_number, 250.0, "HZ", "real-time control tick (250)"),
        ("--physics-dt", positive_number, 0.001, "S", "physics step (0.001 s)"),
        ("--load-compid", int, 197, "ID", "component id of the load's ODOMETRY"),
        ("--load-rate", non_negative_number, 50.0, "HZ", "load ODOMETRY rate (50)"),
        ("--load-noise", non_negative_number, 0.0, "M", "load position noise sigma"),
        ("--load-latency", non_negative_number, 0.0, "S", "load measurement latency"),
    )  # fmt: skip
    p.add_argument(
        "--home", type=_wrap(_home), metavar="LAT,LON,ALT", help="home position (deg, deg, m AMSL)"
    )
    _add_repeatable(
        p, "--param", _param, "NAME=VALUE", "initial PX4 parameter (repeatable), e.g. COM_OF_LOSS_T=0.5"
    )
    f = p.add_argument_group("faults")
    _add_numbers(
        f,
        ("--loss", non_negative_number, 0.0, "PCT", "packet loss, both ways (%%)"),
        ("--latency", non_negative_number, 0.0, "MS", "outgoing latency (ms, sim time)"),
        ("--jitter", non_negative_number, 0.0, "MS", "uniform ± jitter on the latency"),
    )
    f.add_argument(
        "--blackout", type=_wrap(parse_blackout), metavar="T0:T1", help="link blackout in sim seconds"
    )
    _add_repeatable(
        f,
        "--gust",
        parse_gust,
        "T0:DUR:FX,FY,FZ",
        "1-cos force pulse on the UAV (ENU N at the peak), repeatable",
    )
    f.add_argument(
        "--cable-snap", type=non_negative_number, metavar="T", help="the cable snaps at sim time T"
    )
    _add_repeatable(
        f, "--motor-efficiency", parse_motor, "I:ETA[@T]", "motor I (0..3) at efficiency ETA from sim time T"
    )
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key (32 bytes, companion keygen): sign everything, refuse unsigned "
        "commands and setpoints as PX4 does with a key",
    )
    p.add_argument("--duration", type=positive_number, metavar="S", help="stop after S seconds of sim time")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    return p


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    """Build a SitlConfig; raises ValueError subclasses with one-line messages on bad input."""
    from companion.link.signing import load_key
    from sitl_sim.plant.faults import FaultConfig
    from sitl_sim.plant.params import DEFAULT_VEHICLE_PATH, load_vehicle
    from sitl_sim.plant.scenario import default_scenario, load_scenario
    from sitl_sim.server import SitlConfig

    vehicle = load_vehicle(args.vehicle or DEFAULT_VEHICLE_PATH)
    scenario = (
        load_scenario(args.scenario, vehicle.cable_length_m)
        if args.scenario
        else default_scenario(vehicle.cable_length_m)
    )
    if args.home is not None:
        scenario = dataclasses.replace(
            scenario, home_lat_deg=args.home[0], home_lon_deg=args.home[1], home_alt_m=args.home[2]
        )
    faults = FaultConfig(
        loss_pct=args.loss,
        latency_ms=args.latency,
        jitter_ms=args.jitter,
        blackout_s=args.blackout,
        gusts=tuple(args.gust),
        cable_snap_t_s=args.cable_snap,
        motor_faults=tuple(args.motor_efficiency),
    )
    signing_key = None
    if getattr(args, "signing_key", None) is not None:
        key = load_key(args.signing_key)
        for warning in key.warnings:
            print(f"sitl-sim: warning: {warning}", file=sys.stderr)
        signing_key = key.secret
    return SitlConfig(
        connect=args.connect,
        signing_key=signing_key,
        vehicle=vehicle,
        scenario=scenario,
        speed=args.speed,
        lockstep=args.lockstep,
        lockstep_rate_hz=args.lockstep_rate,
        lockstep_timeout_s=args.lockstep_timeout,
        seed=args.seed,
        tick_hz=args.tick_rate,
        physics_dt_s=args.physics_dt,
        load_compid=args.load_compid,
        load_rate_hz=args.load_rate,
        load_noise_m=args.load_noise,
        load_latency_s=args.load_latency,
        faults=faults,
        params=dict(args.param),
    )


async def _serve(sim: SitlServer, duration_s: float | None) -> int:
    from companion.link.transport import TransportError

    cfg = sim.config
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        await sim.start()
    except TransportError as exc:
        print(f"sitl-sim: {exc}", file=sys.stderr)
        return 1
    try:
        where = cfg.connect
        with contextlib.suppress(AttributeError):
            host, port = sim.local_address
            where += f" (bound {host}:{port})"
        clock = f"lockstep {cfg.lockstep_rate_hz:g} Hz" if cfg.lockstep else f"speed x{cfg.speed:g}"
        print(
            f"sitl-sim: {sim.vehicle.name} / {sim.scenario.name} on {where}, {clock}, seed {cfg.seed}",
            flush=True,
        )
        waits = [
            asyncio.create_task(stop.wait(), name="signal"),
            asyncio.create_task(sim.run_forever(), name="sim"),
        ]
        if duration_s is not None:
            waits.append(asyncio.create_task(sim.run_until(duration_s, timeout_s=1e9), name="duration"))
        done, pending = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        for t in done:
            if t.get_name() == "sim" and t.exception() is not None:
                print(f"sitl-sim: simulator failed: {t.exception()}", file=sys.stderr)
                return 1
        refused = ""
        if cfg.signing_key is not None:
            r = sim.signing_rejected
            refused = (
                f"; signing refused {r['unsigned']} unsigned, {r['bad_signature']} badly signed, "
                f"{r['replay']} replayed"
            )
        print(
            f"sitl-sim: stopped at t={sim.t_s:.3f} s ({sim.rx_messages} messages in, "
            f"{sim.tx_messages} out{refused})",
            flush=True,
        )
        return 0
    finally:
        await sim.stop()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if any(a == "--px4" or a.startswith("--px4=") for a in argv):  # a real PX4 SITL: docs/px4_sitl.md
        from sitl_sim.hil.cli import main as hil_main

        return hil_main(argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )
    from companion.errors import CargoDqError
    from sitl_sim.server import SitlServer

    try:
        sim = SitlServer(config_from_args(args))
    except (ValueError, CargoDqError) as exc:  # ParamsError, ScenarioError, UrlError, config, key: one line
        print(f"sitl-sim: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_serve(sim, args.duration))
    except KeyboardInterrupt:  # a second Ctrl-C before the handlers are installed
        return 0


if __name__ == "__main__":
    sys.exit(main())
