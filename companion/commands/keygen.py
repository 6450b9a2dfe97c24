"""`companion keygen FILE [--force]`: make a MAVLink 2 signing key.

Writes 32 random bytes (os.urandom) to FILE with mode 0600 and refuses to replace an existing
file unless --force (a replaced key stops every link that used it). Give the same key to the
autopilot with `companion provision-key FILE --connect URL` (docs/security.md). Exit codes:
0 written, 2 refused or not writable.
"""

from __future__ import annotations

import argparse
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="where to write the 32-byte key (mode 0600)")
    parser.add_argument("--force", action="store_true", help="replace FILE if it exists")


def run(args: argparse.Namespace) -> int:
    from companion.link.signing import SigningError, write_new_key

    try:
        write_new_key(args.file, force=args.force)
    except SigningError as exc:
        print(f"companion keygen: {exc}", file=sys.stderr)
        return 2
    print(f"signing key written to {args.file} (32 bytes, mode 0600)")
    return 0
