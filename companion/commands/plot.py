"""`companion plot RUN_DIR [--out DIR]`: draw the figures of a run directory (from its run.csv).

Works on the run directories of `companion fly` and `companion simulate` alike (same CSV).
"""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory holding run.csv")
    parser.add_argument("--out", metavar="DIR", help="where to write the PNGs (default: RUN_DIR)")


def run(args: argparse.Namespace) -> int:
    from companion.logs.plots import PlotError, plot_run

    try:
        paths = plot_run(args.run_dir, args.out)
    except PlotError as exc:
        print(f"companion plot: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(
            f"companion plot: matplotlib is needed ({exc.name} missing): pip install 'cargo-dq[plots]'",
            file=sys.stderr,
        )
        return 2
    for p in paths:
        print(p)
    return 0
