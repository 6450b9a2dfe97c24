"""Run directories of `companion fly`: a new run never truncates an earlier run's files.

Policy (docs/fly.md): the run directory always holds the newest run. Before a run writes its
logs there, the files an earlier run left (flight.tlog, run.csv, summary.json) are moved, as
they are, to a sibling directory named after the time that run last wrote
(`<dir>-YYYYmmdd-HHMMSS`, with `-2`, `-3`, ... when that name is taken). Other files in the
directory are left alone. The move is a rename on the same file system: nothing is copied, so
nothing is half-written if the new run then fails to start.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from companion.errors import CargoDqError

# every file a fly run writes in its directory
RUN_FILES = ("flight.tlog", "run.csv", "summary.json")


class RunDirError(CargoDqError):
    """The earlier run's logs could not be kept aside, so the new run does not start."""


def keep_earlier_run(out_dir: Path) -> Path | None:
    """Move an earlier run's files out of `out_dir` into a fresh sibling; the sibling, or None
    when `out_dir` held no run. Creates `out_dir` when missing."""
    out_dir.mkdir(parents=True, exist_ok=True)
    found = [out_dir / name for name in RUN_FILES if (out_dir / name).is_file()]
    if not found:
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(max(p.stat().st_mtime for p in found)))
    base = out_dir.parent / f"{out_dir.name}-{stamp}"
    dest = base
    for n in range(2, 1000):
        try:
            dest.mkdir(parents=False, exist_ok=False)
            break
        except FileExistsError:
            dest = base.with_name(f"{base.name}-{n}")
        except OSError as exc:
            raise RunDirError(
                f"cannot keep the earlier run aside: {exc.strerror or exc}", file=str(dest)
            ) from exc
    else:
        raise RunDirError("cannot keep the earlier run aside: too many earlier runs", file=str(base))
    for p in found:
        try:
            os.replace(p, dest / p.name)
        except OSError as exc:
            raise RunDirError(
                f"cannot keep the earlier run aside: {exc.strerror or exc}", file=str(p)
            ) from exc
    return dest
