"""The `sitl-sim` command (placeholder until the MAVLink shell lands)."""

from __future__ import annotations

import argparse
import sys

from sitl_sim import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl-sim", description="PX4-like simulator of a quadrotor with a slung load")
    parser.add_argument("--version", action="version", version=f"cargo-dq sitl-sim {__version__}")
    return parser


def main(argv: list[str] | None = None) -> int:
    build_parser().parse_args(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
