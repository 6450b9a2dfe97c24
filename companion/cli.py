"""The `companion` command: a thin dispatcher to the subcommands in companion.commands.

Each subcommand module defines `configure(parser)` and `run(args) -> int`; it is imported only
when chosen, so `companion --help` stays fast and a missing optional dependency of one
subcommand does not break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

from companion import __version__
from companion.errors import CargoDqError

SUBCOMMANDS: dict[str, str] = {
    "demo": "run the dual-quaternion algebra demo",
    "simulate": "fly a mission offline: physics + controller + mode machine in one process",
    "montecarlo": "Monte Carlo robustness study (the paper's Sim 2)",
    "fly": "fly a mission over MAVLink (bundled simulator by default)",
    "plot": "draw the figures of a run directory",
    "keygen": "make a MAVLink 2 signing key (32 random bytes, mode 0600)",
    "provision-key": "send a signing key to an autopilot over a link you trust (SETUP_SIGNING)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"cargo-dq companion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module = _load(name)
        if module is not None:
            module.configure(p)
            p.set_defaults(_module=module)
    return parser


def _load(name: str) -> ModuleType | None:
    try:
        module = name.replace("-", "_")  # command names may have dashes, modules cannot
        return importlib.import_module(f"companion.commands.{module}")
    except ModuleNotFoundError as exc:
        if exc.name == f"companion.commands.{name.replace('-', '_')}":
            return None
        raise


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module = getattr(args, "_module", None)
    if module is None:
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return int(module.run(args) or 0)
    except CargoDqError as exc:  # bad input or a refused run: one line, never a traceback
        print(f"companion {args.command}: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))
    except KeyboardInterrupt:
        print("companion: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
