"""`companion fly MISSION.yaml [--connect URL] [--backend pymavlink|mavsdk] [--rate HZ] [--out DIR]
[--real-hardware] [--seed N] [--signing-key FILE] [--realtime] [-v]`.

Without --connect it starts the bundled simulator on 127.0.0.1 (ephemeral port) and flies the
mission there. Precedence: defaults → the mission's `link` / `sim` sections → these flags, applied
by companion.mission.load.apply_overrides (--connect, --backend, --rate, --real-hardware → link.*,
--seed → sim.seed, the bundled simulator's seed); a bad flag is one line
`companion fly: <command line>: --flag: what is wrong`. Progress lines
(mode transitions with times, vehicle messages, link health, failsafes) go to stdout; the final
line says how it ended. Exit codes: 0 completed, 1 error, 2 bad input or refused, 3 failsafe,
4 another client took the vehicle out of OFFBOARD, 5 mission aborted, 130 interrupted.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import time
from pathlib import Path
from typing import Any

from companion.commands._common import integer_or_text as _integer
from companion.commands._common import number_or_text as _number
from companion.link.backend_registry import BACKENDS


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", metavar="MISSION.yaml", help="mission file (config/missions/*.yaml)")
    parser.add_argument(
        "--connect",
        metavar="URL",
        help="vehicle link: udpin://, udpout://, serial://, tcpin:// "
        "(default: the mission's link.connect, else the bundled simulator)",
    )
    parser.add_argument(
        "--backend",
        metavar="|".join(BACKENDS),
        help="MAVLink backend (default: the mission's, else pymavlink)",
    )
    parser.add_argument(
        "--rate", type=_number, metavar="HZ", help="control rate, 1..250 Hz (default: mission, else 100)"
    )
    parser.add_argument(
        "--out", metavar="DIR", help="run directory (default runs/fly-<mission>-<controller>)"
    )
    parser.add_argument(
        "--real-hardware",
        action="store_true",
        help="confirm that --connect may reach a real autopilot (required unless it is sitl-sim)",
    )
    parser.add_argument(
        "--seed",
        type=_integer,
        metavar="N",
        help="seed of the bundled simulator's random draws (default: the mission's sim.seed, else 0)",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key (32 bytes, companion keygen; docs/security.md): sign all that "
        "is sent and drop unsigned vehicle/load messages (default: the mission's link.signing)",
    )
    parser.add_argument(
        "--realtime", action="store_true", help="run the bundled simulator in real time instead of lockstep"
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")


def _fail(msg: str, code: int = 2) -> int:
    print(f"companion fly: {msg}", file=sys.stderr)
    return code


def resolve(args: argparse.Namespace, mission: Any) -> dict[str, Any] | str:
    """The effective settings (dict, with the overridden mission under "mission") or a one-line
    error (str). The flags go through companion.mission.load.apply_overrides (defaults → file → CLI)."""
    from companion.mission.load import MissionError, apply_overrides

    try:
        mission = apply_overrides(
            mission,
            connect=args.connect,
            backend=args.backend,
            rate_hz=args.rate,
            real_hardware=True if args.real_hardware else None,
            seed=getattr(args, "seed", None),
            signing_key=getattr(args, "signing_key", None),
        )
    except MissionError as exc:
        return str(exc)
    link = mission.link
    connect, backend, rate = link.connect, link.backend, float(mission.sim.control_rate_hz)
    if connect is None and backend == "pymavlink" and not args.realtime:
        period_ms = 1000.0 / rate
        if abs(period_ms - round(period_ms)) > 1e-9:
            return (
                f"--rate: {rate:g} Hz: the bundled lockstep simulator needs a whole-millisecond "
                "period (e.g. 100, 125, 200, 250)"
            )
    if link.signing is not None:
        from companion.link.signing import SigningError, load_key

        if backend == "mavsdk":
            return "--backend mavsdk: MAVSDK has no MAVLink 2 signing (use pymavlink with a key)"
        try:
            load_key(link.signing.key_file)
        except SigningError as exc:
            flag = "--signing-key" if getattr(args, "signing_key", None) else "link.signing.key_file"
            return f"{flag}: {exc}"
    if connect is not None:
        from companion.link.url import UrlError, parse_url

        try:
            parse_url(connect)
        except UrlError as exc:
            return f"--connect: {exc}"
    name = mission.name or Path(args.mission).stem
    out = Path(args.out) if args.out else Path("runs") / f"fly-{name}-{mission.controller.type}"
    return {
        "connect": connect,
        "backend": backend,
        "rate_hz": rate,
        "real_hardware": bool(link.real_hardware),
        "seed": int(mission.sim.seed),
        "out_dir": out,
        "mission": mission,
    }


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not args.verbose:
        # the progress lines already say it (failsafes, saturation): no duplicate WARNING lines
        logging.getLogger("companion.app.offboard").setLevel(logging.ERROR)
    from companion.mission.load import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return _fail(str(exc).splitlines()[0])
    except OSError as exc:
        return _fail(f"{args.mission}: {exc.strerror or exc}")
    settings = resolve(args, mission)
    if isinstance(settings, str):
        return _fail(settings)
    mission = settings["mission"]
    if settings["backend"] == "mavsdk":
        try:
            import mavsdk  # noqa: F401
        except ImportError:
            return _fail(
                "--backend mavsdk: the mavsdk package is not installed (pip install 'mavsdk>=4.1,<5')"
            )

    from companion.app.run import run_fly

    t0 = time.monotonic()

    def progress(line: str) -> None:
        print(f"[{time.monotonic() - t0:7.2f}] {line}", flush=True)

    where = settings["connect"] or "the bundled simulator"
    progress(
        f"fly {args.mission} -> {where} ({settings['backend']}, {settings['rate_hz']:g} Hz); "
        f"logs in {settings['out_dir']}"
    )
    try:
        result = asyncio.run(
            run_fly(
                mission,
                connect=settings["connect"],
                backend=settings["backend"],
                rate_hz=settings["rate_hz"],
                out_dir=settings["out_dir"],
                real_hardware=settings["real_hardware"],
                realtime=args.realtime,
                progress=progress,
            )
        )
    except KeyboardInterrupt:
        return _fail("interrupted before the flight started", 130)
    except Exception as exc:  # a bug, not bad input: one line here, the traceback with -v
        logging.getLogger(__name__).debug("fly failed", exc_info=True)
        first = exc.exceptions[0] if isinstance(exc, BaseExceptionGroup) and exc.exceptions else exc
        where = settings["out_dir"]
        return _fail(f"internal error: {type(first).__name__}: {first} (logs in {where}; -v for details)", 1)
    tr = result.summary.get("track") or {}
    err = tr.get("load_pos_err_max_m")
    st = result.stats
    lat = st.get("latency_us_p99")
    bits = [f"{'completed' if result.completed else 'NOT completed'}: {result.reason}"]
    if err is not None:
        bits.append(f"track load error max {err:.4f} m")
    if lat is not None:
        bits.append(f"latency p99 {lat / 1000:.2f} ms")
    bits.append(f"logs {result.out_dir}")
    line = "; ".join(bits)
    if result.exit_code == 0:
        print(line, flush=True)
    else:
        print(f"companion fly: {line}", file=sys.stderr, flush=True)
    return result.exit_code
